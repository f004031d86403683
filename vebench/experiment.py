"""Train one seed group and record it: the bridge from `Trainer` to the results store."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from vebench import results
from vebench.checkpoint import StoppedForTime, TrainCheckpoint
from vebench.spec import RunSpec, run_id
from vebench.train import TrainResult, make_train


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


# Metrics of the interval in which a seed diverged that are still recorded: the evaluation of
# its last finite parameters (the policy the run stopped with) and the divergence flag.
KEPT_AT_DIVERGENCE = ("eval_return", "diverged")
NOT_TIDY = ("env_steps", "diverged_step")  # the x axis, and a field of the run row


def divergence(result: TrainResult, j: int) -> tuple[int | None, int]:
    """(env step at which seed j diverged or None, index of the interval it diverged in, or
    the number of intervals when it did not)."""
    step = int(result.metrics["diverged_step"][-1, j])
    if step < 0:
        return None, len(result.metrics["diverged"])
    return step, int(np.argmax(result.metrics["diverged"][:, j] > 0))


def tidy_metrics(result: TrainResult, ids: list[str]) -> pd.DataFrame:
    """Long rows (run_id, env_step, metric, value) from a result's [intervals, seeds] arrays.

    A diverged seed's record stops where it diverged, as the paper's runs stop: every interval
    before, then at the step of divergence only `KEPT_AT_DIVERGENCE`, then nothing."""
    frames = []
    for j, rid in enumerate(ids):
        diverged_at, stop = divergence(result, j)
        steps = result.metrics["env_steps"][:, j].astype(np.int64)
        for name, values in result.metrics.items():
            if name in NOT_TIDY:
                continue
            frames.append(
                pd.DataFrame(
                    {
                        "run_id": rid,
                        "env_step": steps[:stop],
                        "metric": name,
                        "value": values[:stop, j].astype(float),
                    }
                )
            )
            if diverged_at is not None and name in KEPT_AT_DIVERGENCE:
                frames.append(
                    pd.DataFrame(
                        {
                            "run_id": [rid],
                            "env_step": [diverged_at],
                            "metric": [name],
                            "value": [float(values[stop, j])],
                        }
                    )
                )
    return pd.concat(frames, ignore_index=True)


def run_rows(
    spec: RunSpec,
    seeds: list[int],
    result: TrainResult | None,
    *,
    started: str,
    wall_s: float,
    prov: dict,
    error: str | None = None,
    tags: dict | None = None,
    first_update_s: float = float("nan"),
) -> list[dict]:
    """One runs-table row per seed: spec, seed, status, provenance, wall times and `tags` (the
    suite and scale that asked for the run; empty strings for `vebench train`).
    first_update_s: seconds from the start of the group's training to its first update;
    `resumed_from_interval` in the row: the intervals restored from a checkpoint (0: none)."""
    rows = []
    for j, seed in enumerate(seeds):
        row = {
            "run_id": run_id(spec, seed),
            "seed": seed,
            "method": spec.method,
            **spec.to_dict(),
            **prov,
            "started_at": started,
            "finished_at": _now(),
            "wall_s": wall_s,
            "program_seeds": ",".join(map(str, seeds)),
            "suite": "",
            "scale": "",
            **(tags or {}),
        }
        row["hidden"] = str(spec.hidden)
        row["model_hidden"] = str(spec.model_hidden)
        if result is None:
            row.update(status="failed", error=error, final_return=float("nan"))
        else:
            diverged_at, stop = divergence(result, j)
            last = min(stop, len(result.metrics["eval_return"]) - 1)
            row.update(
                status="diverged" if diverged_at is not None else "complete",
                error="",
                diverged_at_step=diverged_at,
                final_return=float(result.metrics["eval_return"][last, j]),
                env_steps=int(
                    diverged_at if diverged_at is not None else result.metrics["env_steps"][-1, j]
                ),
                compile_s=result.compile_s,
                first_update_s=first_update_s,
                resumed_from_interval=result.resumed_from,
                **{f"{phase}_s": t for phase, t in result.phase_s.items()},
            )
        rows.append(row)
    return rows


def train_and_record(
    spec: RunSpec,
    seeds: list[int],
    out: Path,
    on_interval: Callable[[int, dict], None] | None = None,
    tags: dict | None = None,
    checkpoint: TrainCheckpoint | None = None,
) -> list[dict]:
    """Train `seeds` of `spec` as one program and write every run to `out` (and append them
    to its tables). `checkpoint`: resume from and save mid-run state (`Trainer.train`).

    A run that raises is recorded with status 'failed' and its error; nothing is re-raised
    except KeyboardInterrupt and the checkpoint's `StoppedForTime` (nothing is written then).
    Returns the rows written.
    """
    spec = spec.resolve()
    prov = results.provenance()  # the code that runs is the code at the start
    started, t0 = _now(), time.perf_counter()
    try:
        trainer = make_train(spec)
        t_train = time.perf_counter()
        result = trainer.train(seeds, on_interval, checkpoint)
    except (KeyboardInterrupt, StoppedForTime):
        raise
    except Exception as exc:  # a failed run is a result, recorded with its error
        rows = run_rows(
            spec,
            seeds,
            None,
            started=started,
            wall_s=time.perf_counter() - t0,
            prov=prov,
            error=f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=5)}",
            tags=tags,
        )
        for row in rows:
            results.write_run(out, row, pd.DataFrame(columns=list(results.METRIC_COLUMNS)))
        results.consolidate(out, [r["run_id"] for r in rows])
        return rows
    rows = run_rows(
        spec,
        seeds,
        result,
        started=started,
        wall_s=time.perf_counter() - t0,
        prov=prov,
        tags=tags,
        first_update_s=t_train - t0 + result.first_update_s,
    )
    metrics = tidy_metrics(result, [r["run_id"] for r in rows])
    for row in rows:
        results.write_run(out, row, metrics[metrics.run_id == row["run_id"]])
    results.consolidate(out, [r["run_id"] for r in rows])
    return rows

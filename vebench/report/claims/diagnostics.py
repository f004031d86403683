"""The cells of claims 7-10, on per-run diagnostics instead of returns: the H-step targets'
variance, mean and distance to the Monte-Carlo return (7, 9), the gradients' spread (8) and the
training times (10)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from vebench.report import stats
from vebench.report.claims.cells import (
    CONFIG,
    DIAGNOSTIC_CLAIMS,
    MARGIN,
    TARGET_SCORE,
    Cell,
    Comparison,
    evaluate,
)
from vebench.report.claims.returns import (
    config_label,
    horizon_curves,
    longest_against_shortest,
    with_waiting,
)

GRADIENT_FLAT = float(np.log(2.0))  # "flat": the critic's spread changes by less than 2x


PAPER_SPEEDUP = 15.0  # "up to 15x faster in wall-clock time" at H = 5


def per_run_log_spread(frame: pd.DataFrame, runs: pd.DataFrame) -> tuple[dict, dict]:
    """Per config key: each run's log of its mean over training of a gradient spread (indexed
    by seed), and how many of its runs' spread vanished. frame: a metric's rows (run_id, value;
    one per interval, each a mean over the interval's updates); runs: `data.per_run` rows.

    A spread of exactly 0 is a measurement, not a gap: every update of that interval had a
    zero gradient (a saturated actor's). It enters the run's mean. A run whose spread is 0 in
    every interval has no log: it takes the smallest per-run value of its agent on its setting
    (`CONFIG[:2]`). Its true value lies below every one measured, so the rule understates the
    vanishing (conservative), and the cell's note counts such runs."""
    ok = frame[np.isfinite(frame.value)]
    with np.errstate(divide="ignore"):
        log_mean = np.log(ok.groupby("run_id").value.mean()).rename("v")
    joined = runs.set_index("run_id").join(log_mean, how="inner").reset_index()
    joined["vanished"] = joined.v == -np.inf
    smallest = (
        joined.v.where(~joined.vanished).groupby([joined[c] for c in CONFIG[:2]]).transform("min")
    )
    joined["v"] = joined.v.where(~joined.vanished, smallest)
    groups = joined.dropna(subset=["v"]).groupby(CONFIG)
    return (
        {key: g.set_index("seed").v.astype(float) for key, g in groups},
        {key: int(g.vanished.sum()) for key, g in groups},
    )


def _diagnostic_cell(c: Comparison, samples: dict, score: str, part: str, note: str = "") -> Cell:
    cell = evaluate(c, samples, {}, score)
    return dataclasses.replace(cell, part=part, note=note)


def _vanished_note(keys, vanished: dict, part: str) -> str:
    k = sum(vanished.get(key, 0) for key in keys)
    if not k:
        return ""
    return (
        f"{k} run(s) whose {part} gradient vanished (spread 0) in every interval take the "
        "smallest per-run value of their agent on this setting"
    )


def gradient_cells(runs: pd.DataFrame, metrics: pd.DataFrame) -> list[Cell]:
    """Per AE curve with two H > 0 reaching `returns.LONG_H`, over its settled points
    (`returns.longest_against_shortest`, as claim 4's cells: a horizon still waiting for seeds
    is named, not compared), the log of each run's mean over training of its gradient std
    (`per_run_log_spread`): the actor's at Hmax minus at Hmin above 0 (it grows), the critic's
    within +-log 2 (flat)."""
    cells = []
    for metric, part, kind, threshold in (
        ("actor_grad_std", "actor", "above", 0.0),
        ("critic_grad_std", "critic", "within", GRADIENT_FLAT),
    ):
        per_run, vanished = per_run_log_spread(metrics[metrics.metric == metric], runs)
        for agent in ("sac", "ddpg"):
            for key, full in horizon_curves(per_run, agent, ("actor",)).items():
                contrast = longest_against_shortest(full, per_run)
                if contrast is None:
                    continue
                (hi, lo), terms, waiting = contrast
                c = Comparison(
                    8,
                    config_label(*key) + f" ({part})",
                    with_waiting(f"log mean {metric}: H={hi} minus H={lo}", waiting),
                    terms,
                    kind,
                    threshold,
                    1.0,
                )
                note = _vanished_note([k for k, _ in terms], vanished, part)
                cells.append(_diagnostic_cell(c, per_run, DIAGNOSTIC_CLAIMS[8], part, note))
    return cells


def target_cells(tv: pd.DataFrame) -> list[Cell]:
    """From the target-variance suite (`data.target_variance_frame`), per setting, with the run
    (seed) as the unit (checkpoints of one run are not independent): each
    run's mean over its checkpoints of log(var(Hmax) / var(Hmin)) (claim 7, above 0), of the
    symmetric relative change of the target mean |m(Hmax) - m(Hmin)| / max(|m(Hmin)|,
    |m(Hmax)|) (claim 7, below MARGIN; bounded by 2 and stable near zero), and of
    log(W(Hmax) / W(Hmin)) (claim 9, below 0)."""
    cells = []
    for setting, g in tv.groupby("setting"):
        hs = sorted(g.h.unique())
        if len(hs) < 2:
            continue
        wide = g.pivot_table(index=["run_id", "env_step"], columns=["kind", "h"], values="value")
        seed_of = g.groupby("run_id").seed.first()
        lo, hi = hs[0], hs[-1]
        tiny = 1e-12
        mean_lo, mean_hi = wide[("target_mean", lo)], wide[("target_mean", hi)]
        values = {
            "variance": np.log(
                np.maximum(wide[("target_var", hi)], tiny)
                / np.maximum(wide[("target_var", lo)], tiny)
            ),
            "mean": np.abs(mean_hi - mean_lo)
            / np.maximum(np.maximum(np.abs(mean_lo), np.abs(mean_hi)), 1e-8),
            "wasserstein": np.log(
                np.maximum(wide[("wasserstein", hi)], tiny)
                / np.maximum(wide[("wasserstein", lo)], tiny)
            ),
        }
        specs = {
            "variance": (7, "above", 0.0, f"mean log(var H={hi} / var H={lo}), per run"),
            "mean": (
                7,
                "below",
                MARGIN,
                f"relative change of the target mean H={lo} -> H={hi}, per run (margin {MARGIN})",
            ),
            "wasserstein": (9, "below", 0.0, f"mean log(W H={hi} / W H={lo}), per run"),
        }
        for part, v in values.items():
            claim, kind, threshold, text = specs[part]
            key = (setting, part)
            per_run = v.groupby(level="run_id").mean()
            samples = {key: per_run.rename(index=seed_of).astype(float)}
            c = Comparison(
                claim, f"{setting}: target {part}", text, ((key, 1.0),), kind, threshold, 1.0
            )
            cells.append(_diagnostic_cell(c, samples, TARGET_SCORE, part if claim == 7 else ""))
    return cells


def timing_cells(runs: pd.DataFrame, timings: pd.DataFrame | None = None) -> list[Cell]:
    """Per setting and device with CE (oracle or learned) and Retrace at H = 5: the ratio of
    their training times of one program. From the controlled timings (`vebench time`, whose
    cells of one measurement saw one host load; those of the newest estimator) where a setting
    and device has them, else from the median full-run walls (wall minus compile), whose loads
    may differ; per CE model (the note says which).
    A timing is one measurement per program, not a distribution over seeds: no interval;
    supported when Retrace is faster (ratio > 1), beside the paper's 'up to 15x'."""
    from vebench.report import timetable

    walls = timetable.measured(runs) if not runs.empty else pd.DataFrame()
    has_timings = timings is not None and not timings.empty
    timed = timetable.timed_by_measurement(timings) if has_timings else pd.DataFrame()
    if not timed.empty:  # a setting's measurements of its newest estimator (`timing.ESTIMATOR`)
        newest = timed.groupby(["setting", "agent", "device"]).estimator.transform("max")
        timed = timed[timed.estimator == newest]
    # (setting, agent, device, CE model) -> (basis, [(CE / Retrace, programs), ...])
    chosen: dict[tuple, tuple[str, list[tuple[float, int]]]] = {}
    for table, basis in ((timed, "timed"), (walls, "walls")):
        if table.empty:
            continue
        at5 = table[(table.horizon == 5) & (table.particles == 1)]
        # A timed ratio is taken within one measurement (one host load), then the median over
        # the measurements; the walls' cells are medians over programs already.
        # Times of programs of different seed counts are not compared (`timetable.measured`).
        by = ["setting", "agent", "device", "seeds_per_program"]
        by += ["measurement"] if basis == "timed" else []
        found = {}
        for key, g in at5.groupby(by):
            retrace = g[g.expansion == "retrace"]
            for _, ce in g[g.expansion == "critic"].iterrows():
                if retrace.empty:
                    continue
                where = (*key[:3], ce.model)
                ratio = float(ce.seconds / retrace.seconds.iloc[0])
                found.setdefault(where, []).append(
                    (ratio, int(min(ce.programs, retrace.programs.iloc[0])))
                )
        for where, values in found.items():
            chosen.setdefault(where, (basis, values))  # timed before walls
    return [_timing_cell(*where, values, basis) for where, (basis, values) in chosen.items()]


def _timing_cell(setting, agent, device, model, values, basis: str) -> Cell:
    """values: (ratio, programs) per measurement (timed) or the one walls' cell."""
    ratio = float(np.median([r for r, _ in values]))
    n = len(values) if basis == "timed" else values[0][1]
    basis = "timed by `vebench time`" if basis == "timed" else "full-run walls"
    est = stats.Estimate(ratio, float("nan"), float("nan"), n)
    return Cell(
        10,
        f"{setting}: {agent.upper()} CE {model} vs Retrace H=5 on {device}",
        "time(CE) / time(Retrace)",
        est,
        "supported" if ratio > 1 else "contradicted",
        DIAGNOSTIC_CLAIMS[10],
        note=f"{ratio:.1f}x, {basis} (paper: up to {PAPER_SPEEDUP:.0f}x)",
    )

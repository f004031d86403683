"""Controlled timing: how long each seed group of a plan would train on this machine, measured in
short interleaved bursts of its programs instead of read from full runs.

A full run's wall says what it took, under whatever else the host ran then: on a shared CPU two
runs of one method can differ twofold, and a time table or a speed claim built from such walls
compares loads as much as methods. `vebench time` measures every group of a plan in one
process, in rounds: each round times a burst (about `burst_s` seconds) of each part of each
group in turn, so a change of the host's load during the measurement falls on every group
alike; a part's cost is its median over the rounds.

A run's training time is a sum of parts whose counts the spec fixes (`workload`):

    train_s = prefill_s + iterations x iteration_s + model_minibatches x minibatch_s
              + evals x (evaluate_s + analysis_s)

- prefill_s: the prefill program (uniform-action collection and the model's pre-training),
  timed once per round from a fresh state;
- iteration_s: one training collection iteration without the model fit (a collection step of
  `num_envs` environments and `num_envs` agent updates), timed as a counted loop; its cost does
  not depend on how full the replay is (minibatches are drawn uniformly);
- minibatch_s: one learned-model minibatch (the schedule fits `model_minibatches` of them over
  the run after pre-training, more as the replay grows: `model_schedule.run_minibatches`);
- evaluate_s, analysis_s: one evaluation, one target analysis (target-variance runs).

Every figure is for one program of the group's seeds (vmapped), as the time table's walls are.
Compilation is measured apart and not part of `train_s`, as the time table leaves it out.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from vebench.model_schedule import MODEL_SCHEDULES, run_minibatches
from vebench.spec import RunSpec
from vebench.suite import SeedGroup, format_seeds

if TYPE_CHECKING:
    import pandas as pd

PART_NAMES = ("prefill", "agent_iterations", "model_minibatches", "evaluate", "target_variance")
COUNTED_PARTS = ("agent_iterations", "model_minibatches")  # timed per unit, in bursts
# Seconds of one timed burst (the counted parts run as many units as fit), and the most units.
BURST_S = 2.0
MAX_UNITS = 100_000
ROUNDS = 3


@dataclasses.dataclass(frozen=True)
class Workload:
    """The counted parts of one run of a resolved spec: training collection iterations, learned
    model minibatches after pre-training (0 without a learned model), evaluations, and target
    analyses (0 unless it is a target-variance run)."""

    iterations: int
    model_minibatches: int
    evals: int
    analyses: int


def workload(spec: RunSpec) -> Workload:
    """The parts `train_s` counts for `spec` (resolved here)."""
    spec = spec.resolve()
    budget = spec.budget()
    minibatches = 0
    if spec.model == "learned" and spec.horizon > 0:  # `RunPrograms.fits_model`
        schedule = MODEL_SCHEDULES[spec.model_schedule]
        pretrain = schedule.pretrain_minibatches(
            budget.prefill_iters * spec.num_envs, spec.model_batch_size
        )
        minibatches = run_minibatches(schedule, spec) - pretrain
    analyses = spec.evals if spec.tv_horizons else 0
    return Workload(sum(budget.interval_iters), minibatches, spec.evals, analyses)


@dataclasses.dataclass(frozen=True)
class PartCosts:
    """Seconds of each part for one program of the group's seeds (NaN-free; 0 for a part the
    run does not have)."""

    prefill_s: float
    iteration_s: float
    minibatch_s: float
    evaluate_s: float
    analysis_s: float


def train_seconds(work: Workload, costs: PartCosts) -> float:
    """The estimated training time of one program: the module docstring's sum."""
    return (
        costs.prefill_s
        + work.iterations * costs.iteration_s
        + work.model_minibatches * costs.minibatch_s
        + work.evals * costs.evaluate_s
        + work.analyses * costs.analysis_s
    )


def config_id(spec: RunSpec) -> str:
    """A 12-hex-digit id of a resolved spec (all its seeds): timings of one configuration made
    by different commands or suites share it."""
    payload = json.dumps({"spec": spec.resolve().to_dict()}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:12]


class GroupTimer:
    """The compiled parts of one seed group and a prefilled state to time them from."""

    def __init__(self, group: SeedGroup):
        import jax
        import jax.numpy as jnp

        from vebench.train import make_train

        self.group = group
        self.trainer = make_train(group.spec)
        spec = self.trainer.spec
        self.work = workload(spec)
        names = ["init", "prefill", "agent_iterations", "evaluate"]
        names += ["model_minibatches"] if self.work.model_minibatches else []
        names += ["target_variance"] if self.work.analyses else []
        self.programs, self.compile_s = self.trainer.executables(names, len(group.seeds))
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(group.seeds, jnp.uint32))
        self.fresh = jax.block_until_ready(self.programs["init"](keys))
        self.state = jax.block_until_ready(self.programs["prefill"](self.fresh))
        self.units: dict[str, int] = {}  # counted part -> units per burst, set by `calibrate`
        self.samples: dict[str, list[float]] = {part: [] for part in self.parts}
        self.loads: list[float] = []

    @property
    def parts(self) -> list[str]:
        """The parts this group's runs have, in the order a round times them."""
        return [p for p in PART_NAMES if p in self.programs]

    def _call(self, part: str, units: int) -> float:
        """Seconds of one call of `part` (`units` units of a counted part)."""
        import jax
        import jax.numpy as jnp

        exe = self.programs[part]
        if part == "prefill":
            args = (self.fresh,)
        elif part in COUNTED_PARTS:
            args = (self.state, jnp.int32(units))
        else:
            args = (self.state,)
        t0 = time.perf_counter()
        jax.block_until_ready(exe(*args))
        return time.perf_counter() - t0

    def calibrate(self, burst_s: float) -> None:
        """Warm each part with one call and size the counted parts' bursts to about `burst_s`:
        a call's fixed cost (dispatch, the state's copy) is tens of milliseconds, so the units
        grow eightfold until a call takes a quarter of the burst, then scale to the burst."""
        for part in self.parts:
            self._call(part, 1)
            if part not in COUNTED_PARTS:
                continue
            units, seconds = 1, self._call(part, 1)
            while seconds < burst_s / 4 and units < MAX_UNITS:
                units = min(units * 8, MAX_UNITS)
                seconds = self._call(part, units)
            self.units[part] = int(min(max(round(units * burst_s / seconds), 1), MAX_UNITS))

    def time_round(self, load: Callable[[], float]) -> None:
        """Time each part once, per unit, and record the host's load after the round."""
        for part in self.parts:
            units = self.units.get(part, 1)
            self.samples[part].append(self._call(part, units) / units)
        self.loads.append(load())

    def costs(self) -> PartCosts:
        """Each part's median over the rounds timed so far."""
        med = {p: statistics.median(v) for p, v in self.samples.items() if v}
        return PartCosts(
            prefill_s=med.get("prefill", 0.0),
            iteration_s=med.get("agent_iterations", 0.0),
            minibatch_s=med.get("model_minibatches", 0.0),
            evaluate_s=med.get("evaluate", 0.0),
            analysis_s=med.get("target_variance", 0.0),
        )


def measure(
    groups: list[SeedGroup],
    echo: Callable[[str], None],
    rounds: int = ROUNDS,
    burst_s: float = BURST_S,
    load: Callable[[], float] | None = None,
    on_round: Callable[[list[GroupTimer], int], None] | None = None,
) -> list[GroupTimer]:
    """Compile and prefill every group, then `rounds` rounds, each timing every part of every
    group once in turn (`GroupTimer.time_round`); `on_round(timers, r)` after each round (to
    save what is measured so far). Holds every group's programs and state at once."""
    from vebench.train import host_load

    load = load or host_load
    timers = []
    for i, group in enumerate(groups, 1):
        echo(f"[compile {i}/{len(groups)}] {group.label}, seeds {format_seeds(group.seeds)}")
        timer = GroupTimer(group)
        timer.calibrate(burst_s)
        timers.append(timer)
    for r in range(1, rounds + 1):
        for timer in timers:
            timer.time_round(load)
        echo(f"[round {r}/{rounds}] {len(timers)} groups timed")
        if on_round is not None:
            on_round(timers, r)
    return timers


def timing_row(timer: GroupTimer, tags: dict, prov: dict, measured_at: str) -> dict:
    """One row of a timings table: the group's resolved spec, its workload, each part's median
    cost, the estimated training seconds of one program of its seeds, the host's median load
    over the rounds, and provenance (`results.provenance`)."""
    spec, costs, work = timer.trainer.spec, timer.costs(), timer.work
    return {
        "config_id": config_id(spec),
        "spec_json": json.dumps(spec.to_dict(), sort_keys=True),
        "label": timer.group.label,
        "method": spec.method,
        **spec.to_dict(),
        "hidden": str(spec.hidden),
        "model_hidden": str(spec.model_hidden),
        "program_seeds": ",".join(map(str, timer.group.seeds)),
        **tags,
        **dataclasses.asdict(work),
        **dataclasses.asdict(costs),
        "train_s": train_seconds(work, costs),
        "compile_s": timer.compile_s,
        "rounds": len(timer.loads),
        "host_load": statistics.median(timer.loads) if timer.loads else float("nan"),
        **prov,
        "measured_at": measured_at,
    }


TIMINGS_DIR = "timings"  # in a results store: one CSV per `vebench time` command


def timings_path(out, suite: str, scale: str, stamp: str, pid: int) -> Path:
    """`out/timings/SUITE-SCALE-STAMP-PID.csv`: each command writes its own file."""
    return Path(out) / TIMINGS_DIR / f"{suite}-{scale}-{stamp}-{pid}.csv"


def write_timings(path, timers: list[GroupTimer], tags: dict, prov: dict, measured_at: str):
    """The rows of `timers` as one CSV at `path`, atomically (a kill leaves the previous
    round's file or none)."""
    import pandas as pd

    from vebench.results import atomic_write

    rows = [timing_row(t, tags, prov, measured_at) for t in timers]
    atomic_write(path, pd.DataFrame(rows).to_csv(index=False))


def read_timings(root) -> pd.DataFrame:
    """Every timings row in `root/**/timings/*.csv` (hidden folders skipped), with the file it
    came from; an unreadable file is skipped (a timing is a measurement to repeat, not a
    result)."""
    import pandas as pd

    root = Path(root)
    frames = []
    for path in sorted(root.glob(f"**/{TIMINGS_DIR}/*.csv")):
        if any(part.startswith(".") for part in path.relative_to(root).parts):
            continue
        try:
            frames.append(pd.read_csv(path).assign(timings_file=str(path)))
        except (OSError, ValueError, pd.errors.ParserError):
            continue
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def format_timings(timers: list[GroupTimer]) -> str:
    """A text table: per group, the estimated training time of one program and its parts."""
    from vebench.report.timetable import human

    lines = [
        "group | seeds | est. training | per iteration | per model minibatch | host load",
    ]
    for t in timers:
        c = t.costs()
        load = statistics.median(t.loads) if t.loads else float("nan")
        minibatch = f"{c.minibatch_s * 1e3:.1f} ms" if t.work.model_minibatches else "-"
        lines.append(
            f"{t.group.label} | {len(t.group.seeds)} | {human(train_seconds(t.work, c))} | "
            f"{c.iteration_s * 1e3:.2f} ms | {minibatch} | {load:.1f}"
        )
    return "\n".join(lines)

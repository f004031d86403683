"""Controlled timing: how long each seed group of a plan would train on this machine, measured in
short interleaved bursts of its programs instead of read from full runs.

A full run's wall says what it took, under whatever else the host ran then: on a shared CPU two
runs of one method can differ twofold, and a time table or a speed claim built from such walls
compares loads as much as methods. `vebench time` measures every group of a plan in one
process, in rounds: each round times a burst (about `burst_s` seconds) of each part of each
group in turn, so a change of the host's load during the measurement falls on every group
alike; a part's cost is its median over the rounds. A counted part (a loop of `units`
iterations or minibatches) is timed at its burst's units and at none: the difference over the
units is its cost per unit, the call at none its fixed cost (dispatch, the state's copy, the
interval's end-of-interval diagnostics), which a run pays once per interval, not per unit.

A run's training time is a sum of parts whose counts the spec fixes (`workload`):

    train_s = prefill_s + iterations x iteration_s
              + (model_minibatches - iterations x iteration_minibatches) x minibatch_s
              + evals x (interval_fixed_s + evaluate_s + analysis_s)

- prefill_s: the prefill program (uniform-action collection and the model's pre-training),
  timed once per round from a fresh state;
- iteration_s: one training collection iteration as the run's interval program runs it (a
  collection step of `num_envs` environments, the model fit the schedule gives that step, and
  `num_envs` agent updates), timed as a counted loop from the prefilled state; apart from the
  fit, its cost does not depend on how full the replay is (minibatches are drawn uniformly);
- iteration_minibatches: the model minibatches one timed iteration fitted (counted, not timed:
  the schedule's count on the prefilled replay, at least its minimum per step), already in
  iteration_s. Timing the fit inside the iteration matters: interleaved with the agent's
  updates a minibatch costs more than in a loop of minibatches (about 11% of a CE learned
  iteration on InvertedPendulum, measured on 2 cores at load 5);
- interval_fixed_s: an interval program's call at no iterations (its model-error diagnostics
  and the state's copy), once per interval: a quarter of a second for CE learned on
  InvertedPendulum at load 5, which at a burst's 4 iterations would have added 30% to each;
- minibatch_s: one learned-model minibatch in a loop of them, the cost of the minibatches the
  schedule adds as the replay grows (`model_schedule.run_minibatches` counts them all after
  pre-training);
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

PART_NAMES = ("prefill", "interval", "model_minibatches", "evaluate", "target_variance")
COUNTED_PARTS = ("interval", "model_minibatches")  # timed per unit (iteration), in bursts
# Seconds of one timed burst (the counted parts run as many units as fit), and the most units.
BURST_S = 2.0
MAX_UNITS = 100_000
# The estimator's version, in every row: 1 timed the iteration without its model fit and spread
# a counted call's fixed cost over its units (learned rows 10-25% low); 2 is the sum above. A
# file without the column is version 1. The tables take a configuration's newest-version
# measurements first (`report.timetable.timed`, `report.coverage.timed_seconds`).
ESTIMATOR = 2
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
    iteration_minibatches: float = 0.0  # model minibatches inside one timed iteration
    interval_fixed_s: float = 0.0  # an interval call's cost at no iterations


def train_seconds(work: Workload, costs: PartCosts) -> float:
    """The estimated training time of one program: the module docstring's sum."""
    beyond = max(work.model_minibatches - work.iterations * costs.iteration_minibatches, 0.0)
    return (
        costs.prefill_s
        + work.iterations * costs.iteration_s
        + beyond * costs.minibatch_s
        + work.evals * (costs.interval_fixed_s + costs.evaluate_s)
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
        names = ["init", "prefill", "interval", "evaluate"]
        names += ["model_minibatches"] if self.work.model_minibatches else []
        names += ["target_variance"] if self.work.analyses else []
        self.programs, self.compile_s = self.trainer.executables(names, len(group.seeds))
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(group.seeds, jnp.uint32))
        self.fresh = jax.block_until_ready(self.programs["init"](keys))
        self.state = jax.block_until_ready(self.programs["prefill"](self.fresh))
        self.units: dict[str, int] = {}  # counted part -> units per burst, set by `calibrate`
        self.iteration_minibatches = 0.0  # model minibatches per timed iteration, by `calibrate`
        self.samples: dict[str, list[float]] = {part: [] for part in self.parts}
        self.fixed: dict[str, list[float]] = {part: [] for part in COUNTED_PARTS}
        self.loads: list[float] = []
        self.speeds: list[float] = []  # the host's GFLOP/s after each round (`vebench.hostspeed`)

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
        the units grow eightfold until a call takes a quarter of the burst, then scale to the
        burst (a call's fixed cost is timed apart, `time_round`)."""
        for part in self.parts:
            self._call(part, 1)
            if part not in COUNTED_PARTS:
                continue
            units, seconds = 1, self._call(part, 1)
            while seconds < burst_s / 4 and units < MAX_UNITS:
                units = min(units * 8, MAX_UNITS)
                seconds = self._call(part, units)
            self.units[part] = int(min(max(round(units * burst_s / seconds), 1), MAX_UNITS))
        if "interval" in self.units:
            self.iteration_minibatches = self.fitted_per_iteration(self.units["interval"])

    def fitted_per_iteration(self, units: int) -> float:
        """Model minibatches per iteration of an `interval` call of `units` iterations from the
        timed state (the same for every call: each starts from that state)."""
        import numpy as np

        _, metrics = self.programs["interval"](self.state, np.int32(units))
        after = float(np.asarray(metrics["model_minibatches"])[0])
        return (after - float(np.asarray(self.state.model_minibatches)[0])) / units

    def time_round(self, load: Callable[[], float], speed: Callable[[], float]) -> None:
        """Time each part once and record the host's load and speed after the round: a counted
        part at its burst's units and at none, its cost per unit the difference over the units
        (at least 0) and its fixed cost the call at none."""
        for part in self.parts:
            if part not in COUNTED_PARTS:
                self.samples[part].append(self._call(part, 1))
                continue
            units = self.units[part]
            burst, fixed = self._call(part, units), self._call(part, 0)
            self.samples[part].append(max(burst - fixed, 0.0) / units)
            self.fixed[part].append(fixed)
        self.loads.append(load())
        self.speeds.append(speed())

    def costs(self) -> PartCosts:
        """Each part's median over the rounds timed so far."""
        med = {p: statistics.median(v) for p, v in self.samples.items() if v}
        return PartCosts(
            prefill_s=med.get("prefill", 0.0),
            iteration_s=med.get("interval", 0.0),
            minibatch_s=med.get("model_minibatches", 0.0),
            evaluate_s=med.get("evaluate", 0.0),
            analysis_s=med.get("target_variance", 0.0),
            iteration_minibatches=self.iteration_minibatches,
            interval_fixed_s=statistics.median(self.fixed["interval"] or [0.0]),
        )


# `vebench time` holds every group's compiled programs at once, and XLA's CPU executables take
# thousands of memory mappings each group (about 2,500 for a diminishing-horizon group on
# InvertedPendulum): past the kernel's vm.max_map_count (65,530 by default) LLVM aborts the
# process mid-compilation. The plan stops before that, at this share of the limit.
MAP_SHARE = 0.9


class MapLimitError(RuntimeError):
    """The plan's compiled programs would not fit in the kernel's memory-map limit."""


def memory_maps() -> tuple[int, int] | None:
    """(this process's memory mappings, the kernel's limit vm.max_map_count); None where
    /proc does not say (not Linux)."""
    try:
        with open("/proc/self/maps") as maps:
            count = sum(1 for _ in maps)
        limit = int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return None
    return count, limit


def check_map_budget(before: int, now: int, limit: int, compiled: int, groups: int) -> None:
    """Raise `MapLimitError` when `groups` groups would pass `MAP_SHARE` of `limit` mappings:
    `compiled` of them took `now - before` (the process held `before` without them), and the
    rest are projected at their mean."""
    per_group = max(now - before, 0) / compiled
    projected = now + per_group * (groups - compiled)
    budget = MAP_SHARE * limit
    if projected <= budget:
        return
    fits = int((budget - before) // per_group) if per_group else groups
    raise MapLimitError(
        f"the {groups} seed groups would need about {projected:,.0f} memory maps "
        f"({per_group:,.0f} per group, measured on {compiled}) and vm.max_map_count is "
        f"{limit:,}: time at most {max(fits, 1)} groups at once (--only), or raise the limit "
        f"(sysctl -w vm.max_map_count={4 * limit}); nothing written"
    )


def measure(
    groups: list[SeedGroup],
    echo: Callable[[str], None],
    rounds: int = ROUNDS,
    burst_s: float = BURST_S,
    load: Callable[[], float] | None = None,
    on_round: Callable[[list[GroupTimer], int], None] | None = None,
    speed: Callable[[], float] | None = None,
) -> list[GroupTimer]:
    """Compile and prefill every group, then `rounds` rounds, each timing every part of every
    group once in turn (`GroupTimer.time_round`); `on_round(timers, r)` after each round (to
    save what is measured so far). Holds every group's programs and state at once, so it stops
    (`MapLimitError`, before any round) as soon as the groups compiled so far project past the
    kernel's memory-map limit (`check_map_budget`). `load` and `speed` measure the host after
    each group's round (default: its load average and `hostspeed.matmul_gflops`)."""
    from vebench import hostspeed
    from vebench.train import host_load

    load = load or host_load
    speed = speed or hostspeed.matmul_gflops
    timers = []
    start = memory_maps()
    for i, group in enumerate(groups, 1):
        echo(f"[compile {i}/{len(groups)}] {group.label}, seeds {format_seeds(group.seeds)}")
        timer = GroupTimer(group)
        timer.calibrate(burst_s)
        timers.append(timer)
        now = memory_maps()
        if start is not None and now is not None:
            check_map_budget(start[0], now[0], now[1], i, len(groups))
    for r in range(1, rounds + 1):
        for timer in timers:
            timer.time_round(load, speed)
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
        "host_gflops": statistics.median(timer.speeds) if timer.speeds else float("nan"),
        "estimator": ESTIMATOR,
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
    came from and its estimator's version (1 where the file has none); an unreadable file is
    skipped (a timing is a measurement to repeat, not a result)."""
    import pandas as pd

    root = Path(root)
    frames = []
    for path in sorted(root.glob(f"**/{TIMINGS_DIR}/*.csv")):
        if any(part.startswith(".") for part in path.relative_to(root).parts):
            continue
        try:
            frame = pd.read_csv(path).assign(timings_file=str(path))
        except (OSError, ValueError, pd.errors.ParserError):
            continue
        if "estimator" not in frame:
            frame["estimator"] = 1
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def preferred_first(frame: pd.DataFrame, file_column: str, first: tuple[str, ...] = ()):
    """`frame`'s timings rows in the order the tables prefer a configuration's measurements:
    the boolean columns `first` (False first), then the newest estimator (a frame without the
    column is version 1), then the quietest (the lowest host load per core; unrecorded last),
    then the latest file (`file_column`: stamped names sort in time). A caller keeps each
    configuration's first row."""
    per_core = frame.host_load / frame.host_cores.where(frame.host_cores > 0)
    keyed = frame.assign(
        _version=frame.get("estimator", 1), _per_core=per_core.fillna(float("inf"))
    )
    order = [*first, "_version", "_per_core", file_column]
    ascending = [True] * len(first) + [False, True, False]
    ordered = keyed.sort_values(order, ascending=ascending, kind="stable")
    return ordered.drop(columns=["_version", "_per_core"])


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

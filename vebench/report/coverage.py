"""How much of each suite's plan the results hold: for every suite and scale named in the run
rows, per environment, the plan's seed groups and runs and how many of them are recorded, and
the groups still to run (so a report says what it does not show, not only what it shows).

A suite's plan is the repository's suite of that name (`vebench.suite.available()`), so a
report reads the same on every machine; a suite that is not packaged is read from the
`suite_source` path its runs recorded, where that file still exists. A run counts as recorded
when its row is complete or diverged (a diverged run is a result); failed runs are to run.

`hours_done` is the sum of the recorded runs' training walls, per group (`group_wall`: a group
trained a seed at a time took the sum of its programs' walls; a partly recorded group counts
the programs of its recorded seeds). A partly recorded group is still to run, with the seeds it
lacks named. Its estimate is its whole group's, since `vebench run` trains a group's seeds
together in one program and records the missing ones; but where each of its recorded seeds was
trained in a program of its own (`--seeds-apart`, `--seeds N`), the seeds it lacks will be too,
and each is estimated at the mean wall of those programs (`seeds_left_seconds`).

The hours still to run are, for a group measured by `vebench time` (and not partly trained a
seed at a time), its estimated training time there (its quietest measurement of the newest
estimator, `timed_seconds`; `timed` counts these groups), scaled by what its method's
measurements were worth where they can be checked (`timed_scales`: the median ratio of
recorded wall to measurement over the method's groups that have both, where two or more have:
a measurement says what its host, its load and its program's shape, the seeds vmapped together
or trained apart, made of the group, and the recorded runs may have had others), and otherwise
estimated from the recorded walls (`wall_estimates`): per method and setting (a group's spec
without its H), a straight line in H through the walls of its recorded groups, which is how a
group's cost grows (`vebench time-table`). A method with fewer than two recorded horizons has
no line, and the table counts its unmeasured groups as unestimated rather than guess them from
another method.
"""

from __future__ import annotations

import dataclasses
import functools
import re

import numpy as np
import pandas as pd

from vebench import suite as suites
from vebench.report.data import PROGRAM, seeds_per_program, training_seconds
from vebench.spec import RunSpec
from vebench.timing import config_id, preferred_first

COLUMNS = [
    "suite",
    "scale",
    "env",
    "groups",
    "groups_done",
    "runs",
    "runs_done",
    "hours_done",
    "still_to_run",
    "est_hours",
    "timed",
    "unestimated",
]
RECORDED = ("complete", "diverged")


_H = re.compile(r"\bH=(\d+)\b")


def _without_h(label: str) -> tuple[str, int | None]:
    """'sac-ce-oracle H=3 P=1 on ip' -> ('sac-ce-oracle H={} P=1 on ip', 3)."""
    found = _H.search(label)
    if found is None:
        return label, None
    return label[: found.start()] + "H={}" + label[found.end() :], int(found.group(1))


def compact(labels: list[str]) -> str:
    """Group labels that differ only in H: ['sac H=1 P=1 on ip', 'sac H=3 P=1 on ip'] ->
    'sac H=1,3 P=1 on ip'; groups in first-seen order, joined by '; '."""
    merged: dict[str, list[str]] = {}
    for label in labels:
        key, h = _without_h(label)
        merged.setdefault(key, [])
        if h is not None:
            merged[key].append(str(h))
    return "; ".join(k.format(",".join(hs)) if hs else k for k, hs in merged.items())


def walls_of(runs: pd.DataFrame) -> dict[str, tuple[tuple[str, str], float]]:
    """run_id -> (its program, the seconds that program's training took), for the recorded runs.
    A program is named by its `data.PROGRAM` columns, which the runs trained together share.
    The seconds are its compile plus its training (`data.training_seconds`): the program's wall,
    or for a run resumed from a checkpoint (whose wall is its last program's) its last compile
    plus its phases summed over the programs."""
    ok = runs[runs.status.isin(RECORDED)]
    seconds = training_seconds(ok) + ok.compile_s.astype(float).fillna(0.0)
    programs = zip(*(ok[column].astype(str) for column in PROGRAM), strict=True)
    return {
        str(r): (program, float(s))
        for r, program, s in zip(ok.run_id, programs, seconds, strict=True)
    }


def group_wall(run_ids, walls) -> float:
    """The seconds a group's runs took: the sum over the programs that trained them of each
    program's wall (one program for a group trained whole; one per seed for a group trained a
    seed at a time with `--seeds`). walls: `walls_of`; every id must be in it."""
    by_program: dict[tuple[str, str], float] = {}
    for r in run_ids:
        program, seconds = walls[r]
        by_program[program] = max(by_program.get(program, 0.0), seconds)
    return sum(by_program.values())


def method_key(group) -> RunSpec:
    """A seed group's spec with its horizon blanked: the groups of one method and setting at
    every H share it. Labels would not do: a label names only the fields its suite varies, so
    two suites' labels can be equal for different specs (the paper's model schedule and
    diminishing-horizon's cpu one)."""
    return dataclasses.replace(group.spec, horizon=-1)


def recorded_whole(groups, walls):
    """(group, its `group_wall`) for each of `groups` every run of which has a wall in `walls`
    (`walls_of`), once per set of runs (suites that share runs, as model-accuracy shares
    diminishing-horizon's, share groups)."""
    seen = set()
    for group in groups:
        ids = tuple(group.run_ids())
        if ids not in seen and all(r in walls for r in ids):
            seen.add(ids)
            yield group, group_wall(ids, walls)


def wall_estimates(groups, walls: dict) -> dict[RunSpec, tuple[float, float]]:
    """Per method and setting (`method_key`): (a, b) of the least-squares line wall = a + b H
    through its recorded groups' walls, where it has two or more horizons.

    groups: seed groups of the plans. walls: `walls_of` the runs. A group counts when every one
    of its runs has a wall (`recorded_whole`)."""
    points: dict[RunSpec, dict[int, float]] = {}
    for group, wall in recorded_whole(groups, walls):
        points.setdefault(method_key(group), {})[group.spec.horizon] = wall
    lines = {}
    for key, by_h in points.items():
        if len(by_h) >= 2:
            hs, ws = np.array(list(by_h)), np.array(list(by_h.values()))
            slope, intercept = np.polyfit(hs, ws, 1)
            lines[key] = (float(intercept), float(slope))
    return lines


def timed_seconds(timings: pd.DataFrame | None) -> dict[tuple[str, int], float]:
    """(config_id, seeds per program) -> the estimated training seconds of its quietest
    `vebench time` measurement of the newest estimator (lowest host load per core; the latest
    among equals), as the time table takes it (`timetable.timed`)."""
    if timings is None or timings.empty:
        return {}
    seeds = seeds_per_program(timings.program_seeds)
    quietest = preferred_first(timings.assign(seeds=seeds), "timings_file").drop_duplicates(
        ["config_id", "seeds"]
    )
    return {
        (str(c), int(n)): float(v)
        for c, n, v in zip(quietest.config_id, quietest.seeds, quietest.train_s, strict=True)
    }


def timed_scales(groups, walls, timed: dict[tuple[str, int], float]) -> dict[RunSpec, float]:
    """Per method and setting (`method_key`): the median over its groups that are recorded
    whole and measured by `vebench time` (`timed_seconds`) of the group's wall (`group_wall`)
    over its measurement, where it has two or more such groups (one ratio is too noisy a
    scale). groups: seed groups of the plans; walls: `walls_of` the runs."""
    ratios: dict[RunSpec, list[float]] = {}
    for group, wall in recorded_whole(groups, walls):
        measured = _timed(group, timed)
        if measured:
            ratios.setdefault(method_key(group), []).append(wall / measured)
    return {key: float(np.median(r)) for key, r in ratios.items() if len(r) >= 2}


def seeds_left_seconds(group, walls) -> float | None:
    """Seconds the seeds a partly recorded group lacks would take where every recorded seed of
    it was trained in a program of its own: the mean of those programs' walls, times the seeds
    left. None where none of its seeds is recorded, or one came from a program of several seeds
    or of unrecorded seeds (`vebench run` trains such a group whole again). walls: `walls_of`."""
    ids = group.run_ids()
    programs = [walls[r] for r in ids if r in walls]
    if not programs or len(programs) == len(ids):
        return None
    if not all(program_seeds.isdigit() for (_, program_seeds), _ in programs):
        return None  # a program of several seeds, or one whose seeds are not recorded
    return float(np.mean([seconds for _, seconds in programs])) * (len(ids) - len(programs))


def _timed(group, timed: dict[tuple[str, int], float]) -> float | None:
    return timed.get((config_id(group.spec), len(group.seeds)))


def _estimate(group, lines: dict[RunSpec, tuple[float, float]]) -> float | None:
    """Seconds the group would take by its method's line (never below zero), None without one."""
    key = method_key(group)
    if key not in lines:
        return None
    intercept, slope = lines[key]
    return max(intercept + slope * group.spec.horizon, 0.0)


def _to_run_label(group, env: str, recorded: set[str]) -> str:
    """A group still to run, without its environment; a partly recorded one with the seeds it
    still lacks: 'sac-ce-learned H=5 P=1 (seed 2 left)'."""
    label = group.label.replace(f" on {env}", "")
    ids = group.run_ids()
    left = [s for s, r in zip(group.seeds, ids, strict=True) if r not in recorded]
    if len(left) == len(ids):
        return label
    return f"{label} (seed{'s' if len(left) > 1 else ''} {','.join(map(str, left))} left)"


def _group_estimate(group, walls, timed, scales, lines) -> tuple[float | None, bool]:
    """The seconds `group`'s unrecorded runs would take and whether that figure is a `vebench
    time` measurement: its seeds left at its one-seed programs' walls (`seeds_left_seconds`),
    else the quietest newest measurement (`timed_seconds`) times its method's scale
    (`timed_scales`, 1 without one), else the wall-time lines (`wall_estimates`); (None,
    False) where none applies."""
    apart = seeds_left_seconds(group, walls)
    if apart is not None:
        return apart, False
    measured = _timed(group, timed)
    if measured is not None:
        return measured * scales.get(method_key(group), 1.0), True
    return _estimate(group, lines), False


def _rows(name: str, scale_name: str, scale, recorded: set[str], walls, estimate) -> list[dict]:
    """Per environment of `scale`'s plan: its seed groups and runs, how many are recorded, the
    hours its recorded runs took (`group_wall` of each group's recorded runs), the groups still
    to run (`_to_run_label`) and the hours they would take (`estimate`: `_group_estimate` with
    its tables bound)."""
    by_env: dict[str, list] = {}
    for group in scale.groups:
        by_env.setdefault(group.spec.env, []).append(group)
    rows = []
    for env, groups in by_env.items():
        done = {grp: sum(r in recorded for r in grp.run_ids()) for grp in groups}
        to_run = [grp for grp in groups if done[grp] < len(grp.seeds)]
        estimated = [estimate(grp) for grp in to_run]
        estimates = [seconds for seconds, _ in estimated]
        took = [group_wall([r for r in grp.run_ids() if r in walls], walls) for grp in groups]
        known = [e for e in estimates if e is not None]
        rows.append(
            {
                "suite": name,
                "scale": scale_name,
                "env": env,
                "groups": len(groups),
                "groups_done": len(groups) - len(to_run),
                "runs": sum(len(grp.seeds) for grp in groups),
                "runs_done": sum(done.values()),
                "hours_done": round(sum(took) / 3600, 1),
                "still_to_run": compact([_to_run_label(grp, env, recorded) for grp in to_run]),
                "est_hours": round(sum(known) / 3600, 1) if known or not to_run else float("nan"),
                "timed": sum(was_timed for _, was_timed in estimated),
                "unestimated": len(estimates) - len(known),
            }
        )
    return rows


def _shares_runs(scale, recorded: set[str]) -> bool:
    return any(r in recorded for group in scale.groups for r in group.run_ids())


def coverage(
    runs: pd.DataFrame, timings: pd.DataFrame | None = None
) -> tuple[pd.DataFrame, list[str]]:
    """runs: one row per run with run_id, status, suite, scale, suite_source, wall_s and
    resumed_from_interval (as `data.load` gives them); timings: `vebench time` rows
    (`data.Results.timings`) for the estimates. Returns (table with `COLUMNS`, one row
    per suite, scale and environment of its plan; notes on suites whose plan cannot be read).

    Covered: every suite and scale named in the run rows, and every other packaged suite at a
    scale named there whose plan holds a recorded run. A suite made of another's runs (the
    model-accuracy runs are diminishing-horizon's, with the same ids) names none itself."""
    if runs.empty:
        return pd.DataFrame(columns=COLUMNS), []
    recorded = set(runs.run_id[runs.status.isin(RECORDED)].astype(str))
    plans, notes = [], []
    tagged = runs.dropna(subset=["suite", "scale"])
    named = set()
    for (name, scale_name), g in tagged.groupby(["suite", "scale"], sort=True):
        if not str(name) or not str(scale_name):
            continue
        named.add(str(name))
        source = suites.recorded_source(str(name), g.suite_source)
        try:
            if source is None:
                raise suites.SuiteError(f"no suite {name!r} in the repository or on disk")
            plans.append((str(name), str(scale_name), suites.load(source).scale(str(scale_name))))
        except suites.SuiteError as exc:
            notes.append(f"coverage of {name}/{scale_name}: plan unknown ({exc})")
    scale_names = sorted({str(s) for s in tagged.scale if str(s)})
    for name in sorted(set(suites.available()) - named):
        for scale_name in scale_names:
            try:
                scale = suites.load(name).scale(scale_name)
            except suites.SuiteError:  # the suite has no such scale
                continue
            if _shares_runs(scale, recorded):
                plans.append((name, scale_name, scale))
    walls = walls_of(runs)
    groups = [g for _, _, scale in plans for g in scale.groups]
    lines = wall_estimates(groups, walls)
    timed = timed_seconds(timings)
    scales = timed_scales(groups, walls, timed)
    estimate = functools.partial(
        _group_estimate, walls=walls, timed=timed, scales=scales, lines=lines
    )
    rows = [
        row
        for name, sc, scale in plans
        for row in _rows(name, sc, scale, recorded, walls, estimate)
    ]
    frame = pd.DataFrame(rows, columns=COLUMNS)
    return frame.sort_values(["suite", "scale"], kind="stable", ignore_index=True), notes

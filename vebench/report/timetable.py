"""The computation-time table: measured training time per configuration, in human units, with
each cell's ratio to H = 0, and optionally the paper's A100 figures beside it.

A cell is the median, over the programs that trained the configuration, of the program's wall time
minus its compile time (compilation depends on the state of the compilation cache, not on the
method); for a run resumed from a checkpoint, whose wall is its last program's, its phases summed
over all its programs (`data.training_seconds`). Seeds of a group train as one vmapped program, so
a cell is the time of one program of `seeds_per_program` seeds; the paper's figures are per
training run. A configuration trained in programs of different sizes (a group trained a seed at a
time with `--seeds`) has one cell per size, and a ratio to H = 0 only to a plain agent's program of
the same size: on a CPU a program's time grows with its seeds, on a GPU it hardly does, so times of
different sizes are not compared. `timed` makes the same table from `vebench time`'s estimates (the
parts of every group timed in interleaved bursts, so one measurement's cells saw one load; a cell
timed by several measurements is one of those that timed H = 0, the newest estimator's, its
quietest). Beside each cell, `host_load`: the median over its programs of the host's 1-minute load
average during training (`vebench.train.host_load`), and `host_cores`: a load above the cores means
the program shared them, and its time is not the method's alone (NaN for runs from before the load
was recorded); `host_gflops`: the median over its programs of the host's speed on a fixed kernel
(`vebench.hostspeed`), which tells a slower host from a busier one (NaN before it was recorded).
"""

from __future__ import annotations

from importlib import resources

import numpy as np
import pandas as pd

from vebench import timing
from vebench.report.data import (
    EXPANSION_SHORT,
    HOST_SUMMARIES,
    PROGRAM,
    in_paper_order,
    seeds_per_program,
)
from vebench.report.markdown import markdown_table

# The paper's rows: its table reports SAC with oracle dynamics (and model-free Retrace).
PAPER_METHOD = {
    ("sac", "critic", "oracle"): "SAC-CE",
    ("sac", "actor", "oracle"): "SAC-AE",
    ("sac", "none", "none"): "SAC-CE",  # H = 0: the paper's rows share one plain SAC
    ("sac", "retrace", "none"): "Retrace",
}
PAPER_ENV = {
    "inverted_pendulum": "InvertedPendulum",
    "hopper": "Hopper+Walker2d",
    "walker2d": "Hopper+Walker2d",
    "halfcheetah": "HalfCheetah",
}


def human(seconds: float) -> str:
    """42s, 12m05s, 3h20m; '-' for NaN."""
    if not np.isfinite(seconds):
        return "-"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


def paper_times() -> pd.DataFrame:
    """The paper's table, long: env_group, method, horizon, minutes (NaN: not reported)."""
    path = resources.files("vebench") / "data" / "paper_compute_times.csv"
    with path.open() as f:
        wide = pd.read_csv(f, comment="#")
    long = wide.melt(id_vars=["env_group", "method"], var_name="horizon", value_name="minutes")
    long["horizon"] = long.horizon.str[1:].astype(int)
    return long


def _row_name(agent: str, expansion: str, model: str, particles: int) -> str:
    if expansion == "none":
        return agent.upper() + (f" P={particles}" if particles > 1 else "")
    name = f"{agent.upper()}-{EXPANSION_SHORT[expansion]}"
    name += f" ({model})" if model != "none" else ""
    return name + (f" P={particles}" if particles > 1 else "")


def measured(summary: pd.DataFrame) -> pd.DataFrame:
    """Long table: setting, env, method, agent, expansion, model, particles, horizon, seconds,
    ratio_h0, programs, seeds_per_program, device, host_load, host_cores, host_gflops, and the
    cores the cell's programs could run on (process_cores_min / _max over those that recorded
    it, process_cores_unrecorded: how many did not; a pinned program's time is a one-core
    process's, `vebench.placement`).
    summary: `data.per_run` rows (runs with evaluations; failed runs have none and are not
    timed), whose program seconds are `training_s` (`data.training_seconds`: a resumed run's
    phases over all its programs), or rows without it (`timed`'s), whose seconds are wall minus
    compile."""
    s = summary.assign(
        train_s=summary.training_s
        if "training_s" in summary
        else summary.wall_s - summary.compile_s.fillna(0.0)
    )
    for column in (*HOST_SUMMARIES, "host_cores", "process_cores"):
        if column not in s:
            s[column] = np.nan
    config = ["setting", "env", "agent", "expansion", "model", "particles", "horizon"]
    programs = s.drop_duplicates(config + PROGRAM)
    programs = programs.assign(seeds_per_program=seeds_per_program(programs.program_seeds))
    cells = (
        programs.groupby(config + ["seeds_per_program"])
        .agg(
            seconds=("train_s", "median"),
            programs=("train_s", "size"),
            device=("device", lambda d: ",".join(sorted(set(d)))),
            host_load=("host_load", "median"),
            host_cores=("host_cores", "max"),
            host_gflops=("host_gflops", "median"),
            process_cores_min=("process_cores", "min"),
            process_cores_max=("process_cores", "max"),
            process_cores_unrecorded=("process_cores", lambda c: int(c.isna().sum())),
        )
        .reset_index()
    )
    group = ["setting", "agent", "particles", "seeds_per_program"]
    plain = cells[cells.expansion == "none"].set_index(group).seconds
    # A method run at H = 0 with P particles where no plain agent is (AE with P > 1 stays AE at
    # H = 0): its row's ratios are to that H = 0 cell.
    expanded = cells[(cells.expansion != "none") & (cells.horizon == 0)]
    own_h0 = expanded.set_index(group + ["expansion", "model"]).seconds
    methods: dict[tuple, set] = {}  # (setting, agent, P) -> the expanded methods run there
    for r in cells[cells.expansion != "none"].itertuples():
        methods.setdefault((r.setting, r.agent, r.particles), set()).add((r.expansion, r.model))
    rows = []
    for _, c in cells.iterrows():
        where = (c.setting, c.agent, c.particles)
        key = (*where, c.seeds_per_program)
        h0 = plain.get(key, np.nan)
        # The plain H = 0 run is the H = 0 cell of every method row beside it (its own row
        # when there is none).
        targets = (
            [(c.expansion, c.model)]
            if c.expansion != "none"
            else sorted(methods.get(where, {("none", "none")}))
        )
        for exp, model in targets:
            if not np.isfinite(h0) and exp != "none":
                h0 = own_h0.get((*key, exp, model), np.nan)
            rows.append(
                {
                    **c.to_dict(),
                    "expansion": exp,
                    "model": model,
                    "method": _row_name(c.agent, exp, model, c.particles),
                    "ratio_h0": c.seconds / h0 if np.isfinite(h0) else np.nan,
                }
            )
    if not rows:
        return pd.DataFrame(columns=config + ["method", "seconds", "ratio_h0"])
    table = pd.DataFrame(rows)
    rank = {s: i for i, s in enumerate(in_paper_order(table.setting.unique()))}
    return table.sort_values(
        ["setting", "method", "seeds_per_program", "horizon"],
        ascending=[True, True, False, True],
        key=lambda col: col.map(rank) if col.name == "setting" else col,
        ignore_index=True,
    )


def timed_by_measurement(timings: pd.DataFrame) -> pd.DataFrame:
    """`measured`'s long table per `vebench time` measurement (one timings file; column
    `measurement`, and its estimator's version, `estimator`): each ratio to H = 0 within its
    measurement, whose cells saw one host load (NaN where the measurement did not time the
    plain agent)."""
    tables = []
    for path, rows in timings.groupby("timings_file", sort=True):
        table = measured(
            rows.assign(wall_s=rows.train_s, compile_s=0.0, started_at=rows.measured_at.astype(str))
        )
        version = int(rows.estimator.max())  # `timing.read_timings` gives every row one
        tables.append(table.assign(measurement=str(path), estimator=version))
    return pd.concat(tables, ignore_index=True)


def timed(timings: pd.DataFrame) -> pd.DataFrame:
    """`measured`'s long table from `vebench time` rows (`data.Results.timings`): a cell is one
    measurement's of those that timed the configuration (one that also timed the plain agent
    first, then the newest estimator's, `timing.ESTIMATOR`, then the quietest: the lowest host
    load per core): its estimated training time of one program (`vebench.timing`) and its
    ratio to H = 0 within that measurement, whose parts
    were timed in interleaved bursts under one load. Seconds measured on a busier host are not
    averaged in: on shared cores they say how busy the host was; `programs` counts the
    measurements that timed the cell."""
    if timings.empty:
        return pd.DataFrame(columns=["setting", "method", "horizon", "seconds", "ratio_h0"])
    each = timed_by_measurement(timings)
    keys = ["setting", "env", "agent", "expansion", "model", "particles", "horizon", "method"]
    keys += ["seeds_per_program"]
    each = each.assign(
        programs=each.groupby(keys, sort=False).measurement.transform("nunique"),
        _unpaired=~np.isfinite(each.ratio_h0),
    )
    # A measurement that also timed the plain agent (so the cell has a ratio) comes first.
    table = (
        timing.preferred_first(each, "measurement", first=("_unpaired",))
        .drop_duplicates(keys)
        .drop(columns=["_unpaired"])
    )
    rank = {s: i for i, s in enumerate(in_paper_order(table.setting.unique()))}
    return table.sort_values(
        ["setting", "method", "seeds_per_program", "horizon"],
        ascending=[True, True, False, True],
        key=lambda col: col.map(rank) if col.name == "setting" else col,
        ignore_index=True,
    )


def timing_check(timed_table: pd.DataFrame, walls_table: pd.DataFrame) -> pd.DataFrame:
    """Per configuration both timed (`timed`) and trained (`measured`) in programs of the same
    seeds: setting, method, horizon, seeds_per_program,
    the timed estimate and the full-run wall (seconds of one program, compilation excluded),
    their ratio wall / timed and each one's host load; the plain H = 0 cell once per setting,
    agent and particles (`measured` repeats it in every method's row)."""
    columns = ["setting", "method", "horizon", "seeds_per_program", "timed_s", "wall_s"]
    columns += ["wall_over_timed", "timed_host_load", "wall_host_load"]
    columns += ["timed_host_gflops", "wall_host_gflops", "device"]
    if timed_table.empty or walls_table.empty:
        return pd.DataFrame(columns=columns)
    keys = ["setting", "method", "horizon", "seeds_per_program", "device"]
    both = timed_table.merge(walls_table, on=keys, suffixes=("_timed", "_wall"))
    both = both.drop_duplicates(
        ["setting", "agent_timed", "particles_timed", "horizon", "method", "seeds_per_program"]
    )
    h0 = both.horizon == 0
    plain = both[h0].drop_duplicates(
        ["setting", "agent_timed", "particles_timed", "seeds_per_program"]
    )
    plain = plain.assign(
        method=[
            _row_name(a, "none", "none", p)
            for a, p in zip(plain.agent_timed, plain.particles_timed, strict=True)
        ]
    )
    both = pd.concat([plain, both[~h0]])
    return both.assign(
        timed_s=both.seconds_timed,
        wall_s=both.seconds_wall,
        wall_over_timed=both.seconds_wall / both.seconds_timed,
        timed_host_load=both.host_load_timed,
        wall_host_load=both.host_load_wall,
        timed_host_gflops=both.host_gflops_timed,
        wall_host_gflops=both.host_gflops_wall,
    )[columns].sort_values(["setting", "method", "seeds_per_program", "horizon"], ignore_index=True)


CHECK_NOTE = (
    "every configuration both timed by `vebench time` and trained: the timed estimate beside "
    "the full-run wall (seconds of one program, compilation excluded), wall / timed, and the "
    "host's load and speed (GFLOP/s of `vebench.hostspeed`'s kernel) during each (the walls "
    "of runs from before they were recorded: blank)"
)


def with_paper(table: pd.DataFrame) -> pd.DataFrame:
    """`measured` rows plus paper_minutes and paper_ratio_h0 where the paper has the cell."""
    paper = paper_times()
    h0 = paper[paper.horizon == 0].set_index(["env_group", "method"]).minutes
    paper = paper.assign(
        paper_ratio_h0=[
            m / h0[(g, k)]
            for g, k, m in zip(paper.env_group, paper.method, paper.minutes, strict=True)
        ]
    )
    keys = pd.DataFrame(
        {
            "env_group": table.env.map(PAPER_ENV),
            "paper_method": [
                PAPER_METHOD.get((a, e, m)) if p == 1 else None
                for a, e, m, p in zip(
                    table.agent, table.expansion, table.model, table.particles, strict=True
                )
            ],
        }
    )
    merged = pd.concat([table, keys], axis=1).merge(
        paper.rename(columns={"method": "paper_method", "minutes": "paper_minutes"}),
        on=["env_group", "paper_method", "horizon"],
        how="left",
    )
    return merged.drop(columns=["env_group"])


NOTE = (
    "times: training wall time per program, compilation excluded (a run resumed from a "
    "checkpoint: its phases over all its programs); (xr): ratio to the plain "
    "agent at H=0 in the same setting (a row with P particles and no plain agent of its P: to "
    "its own H=0) in programs of as many seeds (a method trained in programs of different "
    "seed counts has a row per count); host load: the range over the row's cells of the "
    "median 1-minute load average while they trained, of the host's cores (above them, the "
    "programs shared the CPU; blank: not recorded); host speed: the range over the row's "
    "cells of the median GFLOP/s of a fixed kernel while they trained (`vebench.hostspeed`: "
    "times of hosts of different speed are not the methods' differences; blank: not recorded); "
    "cores/process: the cores each program's process could run on (a pinned program, "
    "`--pin-workers` or `taskset -c`, trains on one core and its time is not comparable with "
    "a program of the whole host's; unrecorded: runs from before it was recorded)"
)
TIMED_NOTE = (
    "times: the estimated training time of one program, compilation excluded, from `vebench "
    "time` (each part of every group timed in short interleaved bursts, so the cells of one "
    "measurement saw the same host load; not trained); (xr): ratio to the plain agent at H=0 "
    "in the same setting (a row with P particles and no plain agent of its P: to its own H=0), "
    "within one measurement; a configuration timed by several measurements: of those that "
    "timed H=0, the newest estimator's (the column estimator), the quietest (lowest load per "
    "core); host load: the median 1-minute load average during the measurement; host speed: "
    "the median GFLOP/s of a fixed kernel during it (`vebench.hostspeed`; blank: not "
    "recorded); cores/process: the cores the measuring process could run on"
)
PAPER_NOTE = "; paper: NVIDIA A100, oracle dynamics, per run (appendix, 'Computation Times')"


def _value_range(values: pd.Series, decimals: int) -> str:
    """'LO-HI' of the values at `decimals` decimals, one number where both print the same
    (so 5.41 and 5.44 read '5.4', not '5.4-5.4'); '' without a value."""
    values = values.dropna()
    if values.empty:
        return ""
    lo, hi = (f"{v:.{decimals}f}" for v in (values.min(), values.max()))
    return lo if lo == hi else f"{lo}-{hi}"


def _load_range(cells: pd.DataFrame) -> str:
    """'1.9-4.2 of 2 cores' over the cells with a recorded load; '' without one."""
    text, cores = _value_range(cells.host_load, 1), cells.host_cores.dropna()
    if not text:
        return ""
    return text + (f" of {int(cores.max())} cores" if not cores.empty else "")


def _speed_range(cells: pd.DataFrame) -> str:
    """'38-41 GFLOP/s' over the cells with a recorded host speed (`vebench.hostspeed`); ''
    without one."""
    text = _value_range(cells.host_gflops, 0) if "host_gflops" in cells else ""
    return text + " GFLOP/s" if text else ""


def _cores_range(cells: pd.DataFrame) -> str:
    """The cores per process of the cells' programs: '2', '1-2', '1 (2 programs unrecorded)',
    'unrecorded' where none recorded them; '' for cells without the columns."""
    if "process_cores_min" not in cells:
        return ""
    lo, hi = cells.process_cores_min.min(), cells.process_cores_max.max()
    unrecorded = int(cells.process_cores_unrecorded.sum())
    if not np.isfinite(lo):
        return "unrecorded"
    text = f"{lo:.0f}" if lo == hi else f"{lo:.0f}-{hi:.0f}"
    if unrecorded:
        text += f" ({unrecorded} program{'s' if unrecorded > 1 else ''} unrecorded)"
    return text


def wide(table: pd.DataFrame, compare_paper: bool) -> pd.DataFrame:
    """The table as the paper shows it: one row per (setting, method, seeds per program), one
    column per H with 'time (xratio)' (and ' / paper time (xratio)'), then the device and seeds
    per program; rows in the long table's order (settings in the paper's order of
    environments)."""
    horizons = sorted(table.horizon.unique())
    rows = []
    by = ["setting", "method", "seeds_per_program"]
    for (setting, method, _), g in table.groupby(by, sort=False):
        row = {"setting": setting, "method": method}
        for h in horizons:
            c = g[g.horizon == h]
            if c.empty:
                row[f"H={h}"] = ""
                continue
            c = c.iloc[0]
            text = (
                f"{human(c.seconds)} (x{c.ratio_h0:.1f})"
                if np.isfinite(c.ratio_h0)
                else human(c.seconds)
            )
            if compare_paper and np.isfinite(c.get("paper_minutes", np.nan)):
                text += f" / paper {human(60 * c.paper_minutes)} (x{c.paper_ratio_h0:.1f})"
            row[f"H={h}"] = text
        row["device"] = g.device.iloc[0]
        row["seeds/program"] = str(int(g.seeds_per_program.iloc[0]))
        row["host load"] = _load_range(g)
        row["host speed"] = _speed_range(g)
        row["cores/process"] = _cores_range(g)
        rows.append(row)
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame, compare_paper: bool, note: str = NOTE) -> str:
    """`wide` as a Markdown table, with a note on what the cells are (`NOTE` for `measured`,
    `TIMED_NOTE` for `timed`)."""
    if table.empty:
        return "no timed runs in the results"
    return (
        markdown_table(wide(table, compare_paper))
        + "\n"
        + note
        + (PAPER_NOTE if compare_paper else "")
    )

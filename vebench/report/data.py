"""Results for a report: every store under a directory, runs joined to their metrics.

A *setting* is everything of a run's spec except the method (agent, expansion, model), the
horizon, the particles and the seed: runs of one setting are comparable. Its label is the
environment for the environment's most common setting in the report, and the environment plus
the fields that differ from that one for any other (``inverted_pendulum (discount=0.9)``), so
runs of different budgets or discounts are never averaged together.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pandas as pd

from vebench import results
from vebench.envs import ENV_NAMES
from vebench.report.stats import area_under_curve
from vebench.spec import DEFAULT_SPEC, RunSpec

METHOD_FIELDS = ("agent", "expansion", "model", "particles", "horizon")
SETTING_FIELDS = tuple(
    f.name
    for f in dataclasses.fields(RunSpec)
    if f.name not in METHOD_FIELDS + ("env", "profile_phases", "evals", "eval_episodes")
)
# Setting fields with an ablation figure of their own (suites discount-ablation and
# model-schedule): runs that differ from their environment's main setting only in one of these
# are drawn there (`figures.ablation`), and `load` keys them by `setting_but_<field>`.
ABLATED_FIELDS = ("discount", "model_schedule")
# Host measurements of every interval that `per_run` averages over a run (`vebench.hostspeed`).
HOST_SUMMARIES = ("host_load", "host_gflops")
# Columns that exist only in runs of newer code; filled so that old stores load.
OPTIONAL_COLUMNS = {
    "suite": "unknown",
    "scale": "unknown",
    "suite_source": "",
    "compile_s": np.nan,
    "first_update_s": np.nan,
    "env_steps": np.nan,
    "program_seeds": "",
    "error": "",
    "resumed_from_interval": 0,  # runs from before mid-run checkpoints were never resumed
    "host_cores": np.nan,
    "host_cpu": "unknown",
    "process_cores": np.nan,  # vebench.placement: runs from before it did not record them
    "xla_flags": "unknown",
}
# The columns that name the program that trained a run: the runs of one vmapped program share
# them (a group trained a seed at a time with `--seeds` is one program per seed).
PROGRAM = ["started_at", "program_seeds"]
# The figure rows of the paper, in its order: (expansion, model, label).
METHOD_ROWS = (
    ("critic", "oracle", "CE oracle"),
    ("critic", "learned", "CE learned"),
    ("retrace", "none", "Retrace"),
    ("actor", "oracle", "AE oracle"),
    ("actor", "learned", "AE learned"),
)
ROW_LABEL = {(e, m): label for e, m, label in METHOD_ROWS}
EXPANSION_SHORT = {"critic": "CE", "actor": "AE", "retrace": "Retrace"}
# Metrics of the target analysis (suite target-variance) that carry a horizon.
TV_METRIC = re.compile(r"^tv_(wasserstein|target_mean|target_var)_h(\d+)$")


def h0_sources(expansion: str, model: str) -> tuple[tuple[str, str], ...]:
    """Where a method's H = 0 point comes from, in order: its own H = 0 run where it keeps one
    (AE with P > 1), else the plain agent of the same P that the suites share between methods
    (`vebench.spec.plain_at_h0`)."""
    return ((expansion, model), ("none", "none"))


@dataclasses.dataclass(frozen=True)
class Results:
    """runs: one row per run (the store's columns plus `setting`, `method_row`);
    metrics: tidy (run_id, env_step, metric, value) rows of those runs; stores: where from."""

    runs: pd.DataFrame
    metrics: pd.DataFrame
    stores: tuple[Path, ...]
    damaged: tuple[str, ...] = ()  # one line per run left out because its files are damaged
    # `vebench time` rows under the root (`timed_configurations`), labelled with the runs'
    # settings; empty without any.
    timings: pd.DataFrame = dataclasses.field(default_factory=pd.DataFrame)

    @property
    def empty(self) -> bool:
        return self.runs.empty


def find_stores(root: Path) -> list[Path]:
    """`root` and every directory below it that holds a results store (a ``runs/`` folder);
    runner scratch space (``.staging``) is skipped."""
    root = Path(root)
    found = [
        p.parent
        for p in sorted(root.glob("**/runs"))
        if p.is_dir() and not any(part.startswith(".") for part in p.relative_to(root).parts)
    ]
    return found


def in_paper_order(settings) -> list[str]:
    """Setting labels (each begins with its environment's name) in the paper's order of
    environments (`vebench.envs.ENV_NAMES`: InvertedPendulum, Cartpole SwingUp, Hopper, ...),
    then by label; labels of other environments last."""

    def key(label: str):
        ranks = [
            i for i, env in enumerate(ENV_NAMES) if label == env or label.startswith(env + " ")
        ]
        return (ranks[0] if ranks else len(ENV_NAMES), label)

    return sorted(settings, key=key)


def method_label(row) -> str:
    """'SAC', 'SAC CE oracle', 'DDPG Retrace', with ' P=30' for P > 1."""
    base = row["agent"].upper()
    if row["expansion"] != "none":
        base += " " + ROW_LABEL[(row["expansion"], row["model"])]
    return base + (f" P={row['particles']}" if row["particles"] > 1 else "")


def _value(v) -> str:
    """A spec value as a label shows it: 4.0 read back from a table is 4; lists as 0,2,5."""
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    if isinstance(v, (list, tuple)):
        return ",".join(map(str, v))
    return str(v)


def _setting_labels(runs: pd.DataFrame, like: pd.DataFrame | None = None) -> pd.Series:
    """Per run: the environment, and for runs not of the environment's most common setting
    (most runs; the main grid, usually), the fields in which theirs differs from it. With
    `like` (other runs), each environment's most common setting is taken from those where they
    have the environment, so that rows of another kind get the labels of the runs."""
    fields = [f for f in SETTING_FIELDS if f in runs]
    labels = pd.Series(runs["env"].to_numpy(), index=runs.index, dtype=object)
    for env, group in runs.groupby("env"):
        pool = group
        if like is not None and not like.empty and (like["env"] == env).any():
            pool = like[like["env"] == env]
        keys = pool[fields].map(str).agg("|".join, axis=1)
        counts = keys.value_counts()
        most_common = min(counts[counts == counts.max()].index)  # ties: the first by text
        reference = pool.loc[(keys == most_common).idxmax(), fields]
        for idx in group.index:
            diff = [f for f in fields if str(group.at[idx, f]) != str(reference[f])]
            if diff:
                labels[idx] = (
                    f"{env} (" + ", ".join(f"{f}={_value(group.at[idx, f])}" for f in diff) + ")"
                )
    return labels


def load(root: Path) -> Results:
    """Every run (any status) and its metrics from the stores under `root`. A run found in two
    stores (suites share runs) is kept once, from the first store in path order."""
    stores = find_stores(root)
    runs, metrics, damaged = [], [], []
    for store in stores:
        contents = results.read_store(store)
        damaged += [
            f"{damage.line()} in {store}: left out of every statistic"
            for damage in contents.damaged
        ]
        if contents.rows:
            runs.append(results.runs_frame(list(contents.rows.values())).assign(store=str(store)))
            metrics.append(results.metrics_frame(list(contents.metrics.values())))
    if not runs:
        return Results(
            pd.DataFrame(),
            pd.DataFrame(columns=list(results.METRIC_COLUMNS)),
            tuple(stores),
            tuple(damaged),
            timed_configurations(root, pd.DataFrame()),
        )
    runs_df = pd.concat(runs, ignore_index=True).drop_duplicates("run_id").reset_index(drop=True)
    for column, default in OPTIONAL_COLUMNS.items():
        if column not in runs_df:
            runs_df[column] = default
    # Spec fields added after a run was written: that run had the field's default behaviour.
    defaults = DEFAULT_SPEC.to_dict()
    for field in SETTING_FIELDS:
        missing = runs_df[field].isna() if field in runs_df else pd.Series(True, runs_df.index)
        if missing.any():
            column = (
                runs_df[field].astype(object)
                if field in runs_df
                else pd.Series(None, runs_df.index, dtype=object)
            )
            column[missing] = [defaults[field]] * int(missing.sum())
            runs_df[field] = column
    runs_df["setting"] = _setting_labels(runs_df)
    # The ablation figures compare settings that differ only in one field.
    for ablated in ABLATED_FIELDS:
        others = [f for f in SETTING_FIELDS if f != ablated and f in runs_df]
        runs_df[f"setting_but_{ablated}"] = runs_df[["env", *others]].map(str).agg("|".join, axis=1)
    runs_df["method_label"] = runs_df.apply(method_label, axis=1)
    metrics_df = pd.concat(metrics, ignore_index=True).drop_duplicates(
        ["run_id", "env_step", "metric"]
    )
    metrics_df = metrics_df[metrics_df.run_id.isin(runs_df.run_id)].reset_index(drop=True)
    timings = timed_configurations(root, runs_df)
    return Results(runs_df, metrics_df, tuple(stores), tuple(damaged), timings)


def timed_configurations(root: Path, runs: pd.DataFrame) -> pd.DataFrame:
    """The `vebench time` rows under `root` (`vebench.timing.read_timings`), one per seed group
    measured, with the spec's fields as the runs have them (from each row's spec) and the
    `setting` and `method_label` the runs of that spec get; empty without any."""
    from vebench import timing

    rows = timing.read_timings(root)
    if "spec_json" in rows:  # a file without specs cannot be labelled: left out
        rows = rows[rows.spec_json.notna()]
    if rows.empty or "spec_json" not in rows:
        return pd.DataFrame()
    import json

    def spec_of(text) -> dict | None:
        try:
            spec = json.loads(text)
        except (TypeError, ValueError):
            return None
        return spec if isinstance(spec, dict) else None

    parsed = rows.spec_json.map(spec_of)
    rows, parsed = rows[parsed.notna()], parsed[parsed.notna()]
    if rows.empty:
        return pd.DataFrame()
    specs = pd.DataFrame(list(parsed), index=rows.index)
    for field in ("hidden", "model_hidden"):  # as a run row writes them (`experiment.run_rows`)
        specs[field] = [str(tuple(v)) for v in specs[field]]
    kept = rows.drop(columns=[c for c in specs.columns if c in rows.columns])
    frame = pd.concat([kept, specs], axis=1)
    frame["setting"] = _setting_labels(frame, runs)
    frame["method_label"] = frame.apply(method_label, axis=1)
    return frame


def metric_frame(res: Results, metric: str) -> pd.DataFrame:
    """One metric of every run joined to the run's identity: columns run_id, env_step, value,
    setting, env, method_label, agent, expansion, model, particles, horizon, discount, seed,
    status; sorted by run and step."""
    m = res.metrics[res.metrics.metric == metric][["run_id", "env_step", "value"]]
    keys = [
        "run_id",
        "setting",
        "env",
        "method_label",
        *METHOD_FIELDS,
        "discount",
        "model_schedule",
        "seed",
        "status",
    ]
    return (
        m.merge(res.runs[keys], on="run_id")
        .sort_values(["run_id", "env_step"])
        .reset_index(drop=True)
    )


def scores(steps: np.ndarray, returns: np.ndarray, budget_end: float | None) -> dict:
    """A run's final return and AUC from its evaluations (steps, returns sorted by step).

    The diverged-run rule: a run that diverged stopped (its curve ends with the evaluation of the
    policy it stopped with); its score is that policy's return carried to the end of the budget
    (`budget_end`, env steps): final = the last evaluation, AUC over the budget with the last
    value held. Without `budget_end` (complete runs) the curve is used as it is."""
    if budget_end is not None and np.isfinite(budget_end) and budget_end > steps[-1]:
        steps, returns = np.append(steps, budget_end), np.append(returns, returns[-1])
    return {"final": float(returns[-1]), "auc": area_under_curve(steps, returns)}


def seeds_per_program(program_seeds: pd.Series) -> pd.Series:
    """'0,1,2' -> 3: how many seeds the program that trained each run trained."""
    return program_seeds.astype(str).str.count(",") + 1


def training_seconds(runs: pd.DataFrame) -> pd.Series:
    """Per run row: the seconds its program trained, compilation excluded: wall minus compile,
    or for a run resumed from a checkpoint (whose wall and compile are its last program's) its
    phases summed over all its programs (the time after the last checkpoint before a stop is
    lost, so a little short)."""
    wall = runs.wall_s.astype(float) - runs.compile_s.astype(float).fillna(0.0)
    columns = [p for p in results.PHASE_COLUMNS if p in runs]
    phases = sum((runs[p].astype(float).fillna(0.0) for p in columns), start=0.0)
    resumed = runs.resumed_from_interval.fillna(0).astype(float) > 0
    return wall.where(~resumed, phases)


def per_run(res: Results) -> pd.DataFrame:
    """One row per run that has evaluations: identity, status, final return (the last
    evaluation) and AUC (the mean evaluation return over training, `area_under_curve`); a
    diverged run scored by the diverged-run rule (`scores`); host_load and host_gflops, the
    means over its intervals of the host's load average and speed, and process_cores, the
    cores its process could run on (`vebench.placement`; NaN for runs from before they were
    recorded)."""
    curves = metric_frame(res, "eval_return")
    if curves.empty:
        return pd.DataFrame(columns=["run_id", "setting", "final", "auc"])
    runs = res.runs.set_index("run_id")
    budget = runs.steps.where(runs.status == "diverged")
    summary = (
        curves.groupby("run_id")
        .apply(
            lambda g: pd.Series(
                scores(g.env_step.to_numpy(float), g.value.to_numpy(float), budget.get(g.name))
            ),
            include_groups=False,
        )
        .reset_index()
    )
    keys = [
        "run_id",
        "setting",
        *(f"setting_but_{field}" for field in ABLATED_FIELDS),
        "env",
        "method_label",
        *METHOD_FIELDS,
        "discount",
        "model_schedule",
        "seed",
        "status",
        "wall_s",
        "compile_s",
        "device",
        "program_seeds",
        "started_at",
        "host_cores",
        "host_cpu",
        "process_cores",
    ]
    runs = res.runs.assign(training_s=training_seconds(res.runs))
    keys.append("training_s")
    host = res.metrics[res.metrics.metric.isin(HOST_SUMMARIES)]
    means = host.groupby(["run_id", "metric"]).value.mean().unstack("metric")
    means = means.reindex(columns=list(HOST_SUMMARIES))  # a metric no run recorded: NaN
    return summary.merge(runs[keys], on="run_id").merge(
        means, left_on="run_id", right_index=True, how="left"
    )


def target_variance_frame(metrics: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    """The target analysis's per-H metrics (`TV_METRIC`) as rows: run_id, env_step, value,
    kind ('wasserstein' | 'target_mean' | 'target_var'), h, setting, seed, status. metrics:
    tidy metric rows; runs: rows with run_id, setting, seed and status (`Results.runs`,
    `per_run`)."""
    tv = metrics[metrics.metric.str.match(TV_METRIC.pattern)]
    if tv.empty:
        return pd.DataFrame(
            columns=["run_id", "env_step", "value", "kind", "h", "setting", "seed", "status"]
        )
    parsed = tv.metric.str.extract(TV_METRIC.pattern)
    return tv.assign(kind=parsed[0], h=parsed[1].astype(int)).merge(
        runs[["run_id", "setting", "seed", "status"]], on="run_id"
    )

"""How much of each suite's plan the results hold: for every suite and scale named in the run
rows, per environment, the plan's seed groups and runs and how many of them are recorded, and
the groups still to run (so a report says what it does not show, not only what it shows).

A suite's plan is the repository's suite of that name (`vebench.suite.available()`), so a
report reads the same on every machine; a suite that is not packaged is read from the
`suite_source` path its runs recorded, where that file still exists. A run counts as recorded
when its row is complete or diverged (a diverged run is a result); failed runs are to run.
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from vebench import suite as suites

COLUMNS = [
    "suite",
    "scale",
    "env",
    "groups",
    "groups_done",
    "runs",
    "runs_done",
    "still_to_run",
]
RECORDED = ("complete", "diverged")


def _plan_source(name: str, sources: pd.Series) -> str | None:
    """The suite file behind suite `name`: the packaged one, else a recorded path that exists."""
    if name in suites.available():
        return name
    for source in sorted(set(sources.dropna().astype(str))):
        if source.endswith(".toml") and Path(source).is_file():
            return source
    return None


def compact(labels: list[str]) -> str:
    """Group labels that differ only in H: ['sac H=1 P=1 on ip', 'sac H=3 P=1 on ip'] ->
    'sac H=1,3 P=1 on ip'; groups in first-seen order, joined by '; '."""
    merged: dict[str, list[str]] = {}
    for label in labels:
        found = re.search(r"\bH=(\d+)\b", label)
        if found is None:
            merged.setdefault(label, [])
            continue
        key = label[: found.start()] + "H={}" + label[found.end() :]
        merged.setdefault(key, []).append(found.group(1))
    return "; ".join(k.format(",".join(hs)) if hs else k for k, hs in merged.items())


def _rows(name: str, scale_name: str, scale, recorded: set[str]) -> list[dict]:
    """Per environment of `scale`'s plan: its seed groups and runs, how many are recorded, and
    the groups still to run."""
    by_env: dict[str, list] = {}
    for group in scale.groups:
        by_env.setdefault(group.spec.env, []).append(group)
    rows = []
    for env, groups in by_env.items():
        done = {grp: sum(r in recorded for r in grp.run_ids()) for grp in groups}
        to_run = [grp for grp in groups if done[grp] < len(grp.seeds)]
        rows.append(
            {
                "suite": name,
                "scale": scale_name,
                "env": env,
                "groups": len(groups),
                "groups_done": len(groups) - len(to_run),
                "runs": sum(len(grp.seeds) for grp in groups),
                "runs_done": sum(done.values()),
                "still_to_run": compact([grp.label.replace(f" on {env}", "") for grp in to_run]),
            }
        )
    return rows


def _shares_runs(scale, recorded: set[str]) -> bool:
    return any(r in recorded for group in scale.groups for r in group.run_ids())


def coverage(runs: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """runs: one row per run with run_id, status, suite, scale and suite_source (as
    `data.load` gives them). Returns (table with `COLUMNS`, one row per suite, scale and
    environment of its plan; notes on suites whose plan cannot be read).

    Covered: every suite and scale named in the run rows, and every other packaged suite at a
    scale named there whose plan holds a recorded run. A suite made of another's runs (the
    model-accuracy runs are diminishing-horizon's, with the same ids) names none itself."""
    if runs.empty:
        return pd.DataFrame(columns=COLUMNS), []
    recorded = set(runs.run_id[runs.status.isin(RECORDED)].astype(str))
    rows, notes = [], []
    tagged = runs.dropna(subset=["suite", "scale"])
    named = set()
    for (name, scale_name), g in tagged.groupby(["suite", "scale"], sort=True):
        if not str(name) or not str(scale_name):
            continue
        named.add(str(name))
        source = _plan_source(str(name), g.suite_source)
        try:
            if source is None:
                raise suites.SuiteError(f"no suite {name!r} in the repository or on disk")
            scale = suites.load(source).scale(str(scale_name))
        except suites.SuiteError as exc:
            notes.append(f"coverage of {name}/{scale_name}: plan unknown ({exc})")
            continue
        rows += _rows(str(name), str(scale_name), scale, recorded)
    scale_names = sorted({str(s) for s in tagged.scale if str(s)})
    for name in sorted(set(suites.available()) - named):
        for scale_name in scale_names:
            try:
                scale = suites.load(name).scale(scale_name)
            except suites.SuiteError:  # the suite has no such scale
                continue
            if _shares_runs(scale, recorded):
                rows += _rows(name, scale_name, scale, recorded)
    frame = pd.DataFrame(rows, columns=COLUMNS)
    return frame.sort_values(["suite", "scale"], kind="stable", ignore_index=True), notes

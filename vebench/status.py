"""`vebench status DIR`: where every run of the store's suites stands, from the store, the group
claims and, for groups submitted to Slurm, the scheduler.

A run is, in this order of precedence:
- complete / diverged: its record is in the store (a diverged run is a result);
- running: a group that trains it is claimed by a live process (a local runner, a worker, a
  Slurm job), or that group's Slurm job is running. The group is the scale's or one of other
  seeds (`vebench run --seeds 2` trains seed 2 as a group of its own): runs are matched by id.
  Its line names the holder, since when it holds the claim and the intervals in the group's
  newest mid-run checkpoint (where a kill would resume it);
- queued: that group's Slurm job is pending (or requeued);
- failed: its record says failed, or that group's last Slurm job ended without finishing it
  (cancelled, timed out for good, failed, out of memory);
- missing: none of these (not run yet, or damaged: see `vebench verify`).
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

from vebench import locks, results
from vebench.checkpoint import CHECKPOINT_DIR, saved_intervals

STATES = ("complete", "diverged", "running", "queued", "failed", "missing")


@dataclasses.dataclass
class ScaleStatus:
    """The runs of one suite at one scale, counted by state, with a line per group that is
    running, queued or failed."""

    suite: str
    scale: str
    counts: dict[str, int]
    details: list[str]
    note: str = ""  # why the plan (and so `missing`) is unknown, if it is


def _suite_scales(store: results.StoreContents, records: list[dict]) -> dict:
    """(suite, scale) -> the suite's source (`vebench.suite.recorded_source` of the sources
    the run rows and the group/job records name; the first recorded one if none loads)."""
    from vebench import suite as suites

    recorded: dict[tuple[str, str], list[str]] = {}
    for row in [*store.rows.values(), *records]:
        suite, scale = row.get("suite") or "", row.get("scale") or ""
        if suite and scale:
            recorded.setdefault((suite, scale), []).append(row.get("suite_source") or "")
    return {
        (suite, scale): suites.recorded_source(suite, sources)
        or next((s for s in sources if s), suite)
        for (suite, scale), sources in recorded.items()
    }


def _jobs_by_run(records: list[dict]) -> dict[str, list]:
    """run id -> the Slurm job records (`locks.work_records`) of the groups that train it, by
    run as `locks.live_run_claims`."""
    jobs: dict[str, list] = {}
    for rec in records:
        if rec["kind"] == "slurm":
            for run_id in rec.get("run_ids", []):
                jobs.setdefault(run_id, []).append(rec)
    return jobs


def _current_job(candidates: list[dict], states: dict[str, str]) -> dict | None:
    """Of the job records naming a run, the one that decides its state: a running job, else a
    pending one, else the last submitted (an ended job of another group, e.g. a cancelled
    one-seed group, must not hide a live one)."""
    from vebench import slurm

    if not candidates:
        return None

    def rank(rec):
        state = states.get(rec["job_id"])
        return (state == "RUNNING", state in slurm.ACTIVE, str(rec.get("submitted_at", "")))

    return max(candidates, key=rank)


def _scheduler_states(jobs: list[str]) -> tuple[dict[str, str], str]:
    """Job states from Slurm, and a note when they cannot be read."""
    if not jobs:
        return {}, ""
    if shutil.which("squeue") is None or shutil.which("sacct") is None:
        return {}, "squeue/sacct not on PATH: Slurm jobs' states unknown"
    from vebench import slurm

    return slurm.job_states(jobs), ""


def _where_running(out: Path, holder: dict, intervals: int) -> str:
    """'vm pid 12 since 2026-12-22T13:27:45Z, checkpoint after interval 3 of 10' for the
    holder of a running group's claim (its group's `key`, as `locks.live_run_claims` gives
    it); 'starting' before a holder has written its record (or for a running Slurm job)."""
    if "host" not in holder:
        return "starting"
    text = f"{holder['host']} pid {holder['pid']}"
    if holder.get("since"):
        text += f" since {holder['since']}"
    if "key" in holder:
        done = saved_intervals(locks.group_dir(out, holder["key"]) / CHECKPOINT_DIR)
        text += (
            f", checkpoint after interval {done} of {intervals}" if done else ", no checkpoint yet"
        )
    return text


def _running_lines(out: Path, group, holders: dict, holder, job_text: str) -> list[str]:
    """A line per claim training runs of `group` (a group run a seed at a time,
    `--seeds-apart`, has a claim per seed: its line names its seeds), else one for its job."""
    suffix = f"; {job_text}" if job_text else ""
    if not holders:
        where = _where_running(out, holder or {}, group.spec.evals)
        return [f"  running: {group.label}: {where}{suffix}"]
    lines = []
    for run_holder, seeds in holders.values():
        listed = ", ".join(map(str, seeds))
        part = "" if tuple(seeds) == tuple(group.seeds) else f" (seeds {listed})"
        where = _where_running(out, run_holder, group.spec.evals)
        lines.append(f"  running: {group.label}{part}: {where}{suffix}")
    return lines


def store_status(out: Path) -> tuple[list[ScaleStatus], str]:
    """The status of every suite and scale found in store `out`, and a note on the scheduler."""
    from vebench import slurm
    from vebench import suite as suites
    from vebench.group import group_key

    out = Path(out)
    store = results.read_store(out)
    records = locks.work_records(out)
    run_holders, run_jobs = locks.live_run_claims(out, records), _jobs_by_run(records)
    jobs_by_key = {r["key"]: r for r in records if r["kind"] == "slurm"}
    states, note = _scheduler_states(sorted({r["job_id"] for r in records if r["kind"] == "slurm"}))
    statuses = []
    for (suite, scale), source in sorted(_suite_scales(store, records).items()):
        counts = dict.fromkeys(STATES, 0)
        details: list[str] = []
        try:
            groups = suites.load(source).scale(scale).groups
        except suites.SuiteError as exc:
            for row in store.rows.values():
                if (row.get("suite"), row.get("scale")) == (suite, scale):
                    counts[row["status"]] = counts.get(row["status"], 0) + 1
            statuses.append(ScaleStatus(suite, scale, counts, details, f"plan unknown: {exc}"))
            continue
        for g in groups:
            # The claim or job of any group training the run, else the group's own (a claim
            # is held before its group.json is written; a job record may lack run ids).
            key = group_key(g)
            group_holder = locks.claim_holder(out, key)
            if group_holder is not None:
                group_holder = {**group_holder, "key": key}
            group_job = jobs_by_key.get(key)
            holder = job = state = None
            group_counts = dict.fromkeys(STATES, 0)
            holders: dict[str, tuple[dict, list[int]]] = {}  # claim -> (holder, its seeds)
            for seed, rid in zip(g.seeds, g.run_ids(), strict=True):
                row = store.rows.get(rid)
                run_holder = run_holders.get(rid) or group_holder
                run_job = _current_job(run_jobs.get(rid, []), states) or group_job
                run_state = states.get(run_job["job_id"]) if run_job else None
                holder = holder or run_holder
                if job is None and run_job is not None:
                    job, state = run_job, run_state
                if row is not None and row["status"] in ("complete", "diverged"):
                    s = row["status"]
                elif run_holder is not None or run_state == "RUNNING":
                    s = "running"
                    if run_holder is not None:
                        claim = str(run_holder.get("key", run_holder.get("pid")))
                        holders.setdefault(claim, (run_holder, []))[1].append(seed)
                elif run_state in slurm.ACTIVE:
                    s = "queued"
                elif (row is not None and row["status"] == "failed") or (
                    run_state in slurm.ENDED_UNFINISHED
                ):
                    s = "failed"
                else:
                    s = "missing"
                group_counts[s] += 1
            for s, n in group_counts.items():
                counts[s] += n
            job_text = f"Slurm job {job['job_id']} {state or 'state unknown'}" if job else ""
            if group_counts["running"]:
                details.extend(_running_lines(out, g, holders, holder, job_text))
            elif group_counts["queued"]:
                details.append(f"  queued: {g.label}: {job_text}")
            elif group_counts["failed"]:
                log = f"; log {job['stderr']}" if job and state in slurm.ENDED_UNFINISHED else ""
                details.append(f"  failed: {g.label}: {job_text or 'run recorded failed'}{log}")
        statuses.append(ScaleStatus(suite, scale, counts, details))
    return statuses, note


def format_status(out: Path, statuses: list[ScaleStatus], note: str, damaged: int) -> str:
    """The status as text: a line per suite and scale, then its running/queued/failed groups."""
    lines = [f"store {out}" + (f": {damaged} damaged runs (see vebench verify)" if damaged else "")]
    if not statuses:
        lines.append("  no runs recorded or submitted")
    for st in statuses:
        total = sum(st.counts.values())
        parts = ", ".join(f"{st.counts.get(s, 0)} {s}" for s in STATES)
        lines.append(f"suite {st.suite}, scale {st.scale}: {total} runs: {parts}")
        if st.note:
            lines.append(f"  ({st.note}; missing not counted)")
        lines.extend(st.details)
    if note:
        lines.append(f"note: {note}")
    return "\n".join(lines)

"""The Slurm executor: one Slurm job per seed group, submitted through submitit as job arrays.

`submit_scale` submits every group of a scale that is neither complete in the store, nor
claimed by a live process (`vebench.locks`), nor already queued or running under a job this
store submitted (DIR/.work/<key>/slurm.json, checked with `squeue` and `sacct`). Each job runs
`vebench.group.train_group` on a node: it writes into the same store as a local run, so local
runs, Slurm jobs and other people's runs can fill one store together.

Pre-emption and time limits: submitit asks Slurm for SIGUSR2 `signal_delay_s` before the
limit (and Slurm sends it on pre-emption). At once, even while a training interval's
program runs (`vebench.interrupts.act_at_once` runs submitit's handler in a watcher thread),
the job saves the state of its last completed interval (`vebench.checkpoint.save_active`),
submitit requeues it and the job ends; the requeued job resumes from the checkpoint, and its
runs equal those of an uninterrupted job. The interval in flight is computed again, so
`signal_delay_s` need only cover saving a checkpoint. `scancel` (SIGTERM, then
SIGKILL) ends a job without a final checkpoint: the group resumes from its last periodic one
when the command is run again.

submitit is an optional dependency (`pip install 'vebench[slurm]'`): `require_submitit` says
so in one line when it is missing.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

from vebench import locks, results
from vebench.group import CHECKPOINT_EVERY, group_key, missing_seeds, train_group
from vebench.suite import Scale, SeedGroup

# sacct/squeue states of a job that will still run (or runs) and of one that ended without
# finishing its group.
ACTIVE = frozenset(
    [
        "PENDING",
        "RUNNING",
        "REQUEUED",
        "REQUEUE_HOLD",
        "REQUEUE_FED",
        "CONFIGURING",
        "COMPLETING",
        "RESIZING",
        "SUSPENDED",
        "SIGNALING",
        "STAGE_OUT",
        "STOPPED",
        "RESV_DEL_HOLD",
    ]
)
ENDED_UNFINISHED = frozenset(
    [
        "FAILED",
        "CANCELLED",
        "TIMEOUT",
        "NODE_FAIL",
        "PREEMPTED",
        "OUT_OF_MEMORY",
        "BOOT_FAIL",
        "DEADLINE",
    ]
)


class SlurmUnavailable(RuntimeError):
    """The Slurm executor cannot be used here (submitit missing, no sbatch)."""


def require_submitit():
    """The submitit module, or `SlurmUnavailable` with the install line."""
    try:
        import submitit
    except ImportError:
        raise SlurmUnavailable(
            "--executor slurm needs submitit, which is not installed; allowed: install it "
            "with `pip install 'vebench[slurm]'` (or `.venv/bin/pip install submitit==1.5.4`), "
            "or use --executor local"
        ) from None
    if shutil.which("sbatch") is None:
        raise SlurmUnavailable(
            "--executor slurm needs Slurm's sbatch on PATH, and it is not; allowed: run on a "
            "Slurm login node, or use --executor local"
        )
    return submitit


@dataclasses.dataclass(frozen=True)
class SlurmOptions:
    """What each job asks Slurm for."""

    partition: str | None = None
    gpus_per_job: int = 0
    cpus_per_job: int | None = None
    max_jobs_in_flight: int = 64
    time_limit_min: int = 24 * 60
    signal_delay_s: int = 90
    mem_gb: int | None = None  # default: the group's estimate (`vebench.runner`)
    checkpoint_every: int = CHECKPOINT_EVERY
    cache_dir: str | None = None  # the jobs' JAX compilation cache (on a shared filesystem)


class GroupJob:
    """The callable a Slurm job runs: train one seed group into the store. submitit calls
    `checkpoint` on SIGUSR2 (time limit, pre-emption) and requeues what it returns."""

    def __init__(self, group: SeedGroup, out: str, tags: dict, every: int, cache: str | None):
        self.group, self.out, self.tags, self.every, self.cache = group, out, tags, every, cache

    def __call__(self) -> dict:
        import submitit

        from vebench import interrupts
        from vebench.cli import prepare_jax

        prepare_jax(Path(self.cache) if self.cache else None)
        # submitit's handler of the pre-emption signal (checkpoint, requeue, exit) runs as soon
        # as the signal arrives, not once the training interval in flight returns (outside a
        # submitit job there is no handler, and nothing changes).
        interrupts.act_at_once(signal.Signals[f"SIG{submitit.JobEnvironment.USR_SIG}"])

        def progress(k: int, row: dict) -> None:
            print(
                f"interval {k + 1}/{self.group.spec.evals}: env steps {int(row['env_steps'][0])}",
                flush=True,
            )

        outcome = train_group(self.group, Path(self.out), self.tags, progress, self.every)
        statuses = [r["status"] for r in outcome.rows]
        print(f"group {self.group.label}: {outcome.state} {statuses}", flush=True)
        if "failed" in statuses:
            error = next(r["error"] for r in outcome.rows if r["status"] == "failed")
            raise RuntimeError(f"runs failed (recorded in the store): {error.splitlines()[0]}")
        return {"state": outcome.state, "statuses": statuses, "resumed": outcome.resumed_from}

    def checkpoint(self):
        """Save the newest training state now; requeue this job (it resumes from it)."""
        import submitit

        from vebench import checkpoint

        saved = checkpoint.save_active()
        print(f"signal: saved a checkpoint after {saved} intervals; requeued", flush=True)
        return submitit.helpers.DelayedSubmission(self)


def _expand(job_id: str) -> list[str]:
    """sacct's ids of array tasks: '12_3' -> ['12_3'], '12_[0-2,5%4]' -> 12_0, 12_1, 12_2, 12_5."""
    m = re.fullmatch(r"(\d+)_\[([^\]]+)\]", job_id)
    if not m:
        return [job_id]
    ids = []
    for part in m.group(2).split("%")[0].split(","):
        lo, _, hi = part.partition("-")
        ids += [f"{m.group(1)}_{i}" for i in range(int(lo), int(hi or lo) + 1)]
    return ids


def _states_from(command: list[str]) -> dict[str, str]:
    """Job id -> state from squeue's or sacct's 'ID|STATE' lines ('CANCELLED by 0' -> the
    first word; array ranges expanded)."""
    done = subprocess.run(command, capture_output=True, text=True, timeout=60)
    states = {}
    for line in done.stdout.splitlines():
        jid, _, state = line.partition("|")
        for j in _expand(jid.strip()):
            states[j] = (state.split() or ["UNKNOWN"])[0]
    return states


def job_states(job_ids: list[str]) -> dict[str, str]:
    """Scheduler state of each job id ('12' or array task '12_3'): squeue for the jobs Slurm
    still holds, sacct for the ones that ended. An id neither knows is left out."""
    if not job_ids:
        return {}
    arrays = sorted({j.split("_")[0] for j in job_ids})
    states = _states_from(["squeue", "-h", "-r", "-o", "%i|%T", "-j", ",".join(arrays)])
    rest = [j for j in job_ids if j not in states]
    if rest:
        ended = _states_from(["sacct", "-n", "-P", "-X", "-o", "JobID,State", "-j", ",".join(rest)])
        states = {**ended, **states}
    return {j: states[j] for j in job_ids if j in states}


def job_record(out: Path, group: SeedGroup) -> dict | None:
    """The record of the last job submitted for `group` into `out`, if any."""
    path = locks.group_dir(out, group_key(group)) / "slurm.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _estimated_gb(group: SeedGroup) -> int:
    """The memory to ask for a job training `group`: the runner's estimate, in whole GB."""
    from vebench import runner

    need = runner.group_memory_bytes(runner.GroupPlan(group, (), group.seeds, ()))
    return max(1, math.ceil(need / 1e9))


@dataclasses.dataclass
class Submission:
    submitted: list[tuple[SeedGroup, str]]  # (group, job id)
    queued: list[tuple[SeedGroup, str, str]]  # (group, job id, state): already in the queue
    running_elsewhere: list[SeedGroup]
    done: int  # groups complete in the store


def submit_scale(
    scale: Scale, out: Path, options: SlurmOptions, echo: Callable[[str], None], tags: dict
) -> Submission:
    """Submit the groups of `scale` that are neither done, claimed nor queued (see the module
    docstring), as one job array; record each job in its group's DIR/.work/<key>/slurm.json."""
    submitit = require_submitit()
    out = Path(out)
    todo, done, elsewhere = [], 0, []
    records = {}
    for g in scale.groups:
        if not missing_seeds(g, out):
            done += 1
            continue
        if locks.claim_holder(out, group_key(g)) is not None:
            elsewhere.append(g)
            continue
        rec = job_record(out, g)
        records[g] = rec
        todo.append(g)
    states = job_states([r["job_id"] for r in records.values() if r])
    queued, to_submit = [], []
    for g in todo:
        rec = records[g]
        state = states.get(rec["job_id"]) if rec else None
        if state in ACTIVE:
            queued.append((g, rec["job_id"], state))
        else:
            to_submit.append(g)
    submitted = []
    if to_submit:
        folder = out / ".slurm" / "%j"
        executor = submitit.SlurmExecutor(folder=folder, max_num_timeout=100)
        mem = options.mem_gb or max(_estimated_gb(g) for g in to_submit)
        params = dict(
            job_name=f"vebench-{scale.suite}-{scale.name}",
            time=options.time_limit_min,
            signal_delay_s=options.signal_delay_s,
            array_parallelism=options.max_jobs_in_flight,
            mem=f"{mem}GB",
            stderr_to_stdout=False,
        )
        if options.partition:
            params["partition"] = options.partition
        if options.gpus_per_job:
            params["gpus_per_node"] = options.gpus_per_job
        if options.cpus_per_job:
            params["cpus_per_task"] = options.cpus_per_job
        executor.update_parameters(**params)
        with executor.batch():
            jobs = [
                executor.submit(
                    GroupJob(g, str(out), tags, options.checkpoint_every, options.cache_dir)
                )
                for g in to_submit
            ]
        for g, job in zip(to_submit, jobs, strict=True):
            record = {
                "job_id": job.job_id,
                "submitted_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "stdout": str(job.paths.stdout),
                "stderr": str(job.paths.stderr),
                "label": g.label,
                "suite": tags.get("suite", ""),
                "scale": tags.get("scale", ""),
                "suite_source": tags.get("suite_source", ""),
                "run_ids": g.run_ids(),
                "submitted_by": f"{os.uname().nodename}:{os.getpid()}",
            }
            results.atomic_write(
                locks.group_dir(out, group_key(g)) / "slurm.json", json.dumps(record)
            )
            submitted.append((g, job.job_id))
    return Submission(submitted, queued, elsewhere, done)


def wait(
    groups: list[tuple[SeedGroup, str]], echo: Callable[[str], None], poll_s=5.0
) -> dict[str, str]:
    """Wait until none of the jobs `groups` (group, job id) is queued or running; echo each
    state change. Returns the final state of each job id."""
    last: dict[str, str] = {}
    labels = {jid: g.label for g, jid in groups}
    while True:
        states = job_states(list(labels))
        for jid, state in sorted(states.items()):
            if last.get(jid) != state:
                echo(f"  Slurm job {jid} ({labels[jid]}): {state}")
        last.update(states)
        if all(s not in ACTIVE for s in last.values()) and len(last) == len(labels):
            return last
        time.sleep(poll_s)

"""One seed group's unit of work, the same whichever executor runs it (the local runner, a
`--jobs` worker, a Slurm job).

`train_group` claims the group in the store (`vebench.locks.claim_group`: a second writer that
finds it claimed skips it), checks which of its runs are still missing and not being trained
by a live claim on another group (`claimed_elsewhere`: a one-seed group beside the scale's
group of the same runs) and announces those it will record (group.json), both under the store
lock so that two writers never take the same run, trains the whole group
(its seeds share one vmapped program, so a run's numbers depend on its siblings) into the
group's own staging directory with mid-run checkpoints, copies the missing runs into the store
(metrics, then the row, each atomically and byte for byte: runs already in the store are never
rewritten), appends them to the consolidated tables, and clears its scratch space.

Everything of a group in flight lives in DIR/.work/<key>/ (`vebench.locks.group_dir`):
`claim` (the lock and its holder), `staging/` (a store of the group's runs as they are
written), `checkpoint/` (the newest training state, orbax), `group.json` (what the group is
and which runs it records) and `slurm.json` (the job that was submitted for it, if any). A
checkpoint parked in DIR/checkpoints/<key>/ (`vebench.parking`, carried by a commit from
another machine) is copied into it first where it is newer, and removed once the group is
recorded.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

from vebench import checkpoint, locks, parking, results
from vebench.suite import SeedGroup

DONE = ("complete", "diverged")
# Intervals between checkpoints (the default of `vebench run --checkpoint-every`). The paper's
# and the cpu scale's runs have 10 log intervals of minutes to hours each: every 2nd loses at
# most two of them (the smoke suite's 2 intervals take none). Measured: a checkpoint of a
# cpu-scale InvertedPendulum group (3 seeds, CE on the learned model) is 39 MB.
CHECKPOINT_EVERY = 2


def group_key(group: SeedGroup) -> str:
    """The group's name in DIR/.work: a digest of its run ids (spec and seeds)."""
    return hashlib.sha256(",".join(group.run_ids()).encode()).hexdigest()[:16]


def run_status(out: Path, run_id: str) -> str | None:
    """The recorded status of one run of store `out` whose files pass the store's check, else
    None (not recorded, or damaged). Reads that run's files only."""
    loaded = results.read_checked_run(out, run_id)
    return None if loaded is None else loaded[0].get("status")


def missing_seeds(group: SeedGroup, out: Path) -> tuple[int, ...]:
    """The seeds of `group` without a complete or diverged run in `out`."""
    ids = dict(zip(group.seeds, group.run_ids(), strict=True))
    return tuple(s for s in group.seeds if run_status(out, ids[s]) not in DONE)


def claimed_elsewhere(out: Path, group: SeedGroup, key: str) -> dict[int, dict]:
    """seed -> the holder of a live claim on another group of `out` that records this seed's
    run (`locks.live_run_claims`): a group run with `--seeds` (seed 2 alone) has a key of its
    own beside the scale's group of seeds 0-2, and both would train that run. `train_group`
    reads this and announces its own runs under the store lock, so of two writers that start
    at the same instant the second sees the first's group.json."""
    holders = locks.live_run_claims(out, locks.work_records(out), skip_key=key)
    return {
        seed: holders[run_id]
        for seed, run_id in zip(group.seeds, group.run_ids(), strict=True)
        if run_id in holders
    }


@dataclasses.dataclass
class Outcome:
    """What `train_group` did: 'recorded' (rows: the runs it wrote), 'running elsewhere'
    (holder: who has the claim) or 'already done'. elsewhere: the missing seeds it left to a
    live claim on another group (`claimed_elsewhere`), with their holders."""

    state: str
    rows: list[dict] = dataclasses.field(default_factory=list)
    holder: dict | None = None
    resumed_from: int = 0
    elsewhere: dict[int, dict] = dataclasses.field(default_factory=dict)  # seed -> holder


def describe(group: SeedGroup, tags: dict, recorded: tuple[int, ...] | None = None) -> dict:
    """group.json: what a group in DIR/.work is, for `vebench status` and `claimed_elsewhere`.
    `run_ids`: the runs of seeds `recorded` (default all), those its holder will record; the
    group trains all its `seeds` (they share one program) but leaves the rest to others."""
    recorded = group.seeds if recorded is None else recorded
    ids = dict(zip(group.seeds, group.run_ids(), strict=True))
    return {
        "label": group.label,
        "run_ids": [ids[s] for s in group.seeds if s in recorded],
        "seeds": list(group.seeds),
        "suite": tags.get("suite", ""),
        "scale": tags.get("scale", ""),
        "suite_source": tags.get("suite_source", ""),
    }


def train_group(
    group: SeedGroup,
    out: Path,
    tags: dict,
    on_interval: Callable[[int, dict], None] | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
    stop_at: float | None = None,
) -> Outcome:
    """Claim, train and record `group` in store `out` (see the module docstring).
    `checkpoint_every`: intervals between checkpoints; 0 saves only on a scheduler's signal
    (`vebench.checkpoint.save_active`). `tags` (suite, scale) go into every run row.
    `stop_at` (seconds since the epoch): stop before an interval that would end after it,
    raising `checkpoint.StoppedForTime` with the group's state saved and nothing recorded."""
    out = Path(out)
    key = group_key(group)
    with locks.claim_group(out, key) as claim:
        if claim is None:
            return Outcome("running elsewhere", holder=locks.claim_holder(out, key))
        # Under the store lock, so that two writers never both find a run unclaimed: missing
        # seeds another group's live claim records are left to it, the rest announced as ours.
        with locks.store_lock(out):
            todo = missing_seeds(group, out)
            left = {s: h for s, h in claimed_elsewhere(out, group, key).items() if s in todo}
            todo = tuple(s for s in todo if s not in left)
            if todo:
                results.atomic_write(
                    claim.dir / "group.json", json.dumps(describe(group, tags, todo))
                )
        if left and not todo:
            return Outcome("running elsewhere", holder=next(iter(left.values())))
        outcome = Outcome("already done")
        if todo:
            outcome = _train_claimed(
                group, out, tags, on_interval, checkpoint_every, stop_at, claim.dir, todo
            )
        outcome.elsewhere = left
    if outcome.state == "already done" or all(r["status"] in DONE for r in outcome.rows):
        # Safe once the claim has ended: a writer that claims the group now finds it done.
        shutil.rmtree(locks.group_dir(out, key), ignore_errors=True)
        parking.discard(out, key)
    return outcome


def _train_claimed(group, out, tags, on_interval, every, stop_at, work: Path, todo) -> Outcome:
    """`train_group`'s work with the claim held and announced (work/group.json): train the
    whole group into work/staging, copy the runs of seeds `todo` into `out`, append them to
    its tables."""
    from vebench.experiment import train_and_record

    staging = work / "staging"
    shutil.rmtree(staging, ignore_errors=True)  # a dead holder's partial writes
    parking.unpark_group(out, work.name)  # a checkpoint parked on another machine, if newer
    ckpt = checkpoint.TrainCheckpoint(
        work / checkpoint.CHECKPOINT_DIR, every, fingerprint(group), stop_at
    )
    try:
        with checkpoint.active(ckpt):
            rows = train_and_record(group.spec, list(group.seeds), staging, on_interval, tags, ckpt)
    except checkpoint.StoppedForTime:
        ckpt.close()  # its checkpoint stays for the next run; the claim ends with the block
        raise
    keep = [r for r in rows if r["seed"] in todo]
    for row in keep:
        results.copy_run(staging, out, row["run_id"])
    results.consolidate(out, [r["run_id"] for r in keep])
    shutil.rmtree(staging, ignore_errors=True)
    if all(r["status"] in DONE for r in rows):
        ckpt.discard()
    else:
        ckpt.close()  # a failed group keeps its checkpoint: the retry resumes from it
    resumed = max((r.get("resumed_from_interval", 0) or 0 for r in rows), default=0)
    return Outcome("recorded", keep, resumed_from=resumed)


def fingerprint(group: SeedGroup) -> str:
    """The computation a checkpoint belongs to: the group's run ids (spec and seeds) and the
    code's commit."""
    return ",".join(group.run_ids()) + "@" + results.source_commit()

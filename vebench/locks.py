"""File locks that let many writers share one results store, on one machine or on a cluster.

Two kinds, both `flock(2)` locks on a file inside the store:

- a *group claim* (`claim_group`): held by the one process that trains a seed group, for as long
  as it trains it. Another writer that finds the claim held skips the group (it is running
  elsewhere); `vebench status` reports it as running. `live_run_claims` reads which runs the
  live claims train, from the groups' records in DIR/.work (`work_records`), for `vebench
  status` and for a group that shares runs with another (`vebench.group.claimed_elsewhere`).
- the *store lock* (`store_lock`): held for the seconds it takes to append finished runs to the
  consolidated tables, and for the instant a new claim takes to read the others' records and
  write its own (`vebench.group.train_group`).

The kernel releases a process's flock locks when it dies, however it dies (SIGKILL, OOM kill,
a node's Slurm job cancelled), so a dead writer never leaves a stale lock behind. On Linux, NFS
clients implement flock with the server's byte-range locks (NFSv4, or NFSv3 with lockd), so
claims hold across the nodes of a cluster; a filesystem mounted without cluster-wide locks
(e.g. Lustre with `localflock`) would let two nodes train one group, which costs duplicate work
but never a duplicate or corrupt row (run files are keyed by run id and written atomically).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

WORK = ".work"  # DIR/.work/<group key>/: a group's claim, staging, checkpoint and job record


def group_dir(out: Path, key: str) -> Path:
    """DIR/.work/<key>/: the scratch space of one seed group (see `claim_group`)."""
    return Path(out) / WORK / key


def owner() -> dict:
    """Who holds a lock: host, pid and, inside a Slurm job, its job id."""
    return {
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "slurm_job": os.environ.get("SLURM_ARRAY_JOB_ID", os.environ.get("SLURM_JOB_ID", "")),
        "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _try_flock(path: Path, blocking: bool) -> int | None:
    """An open fd of `path` holding an exclusive flock, or None if another holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except PermissionError:  # another user's lock file: flock needs only a read fd
        fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise
    return fd


class Claim:
    """A held group claim: `dir` is the group's scratch space, exclusively the holder's."""

    def __init__(self, out: Path, key: str, fd: int):
        self.dir = group_dir(out, key)
        self.key = key
        self._fd = fd
        with contextlib.suppress(OSError):  # read-only: another user's file keeps its text
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps(owner()).encode())

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
            os.close(self._fd)  # closing the fd releases the flock
            self._fd = None


@contextlib.contextmanager
def claim_group(out: Path, key: str) -> Iterator[Claim | None]:
    """Claim seed group `key` of store `out` for training: yields a `Claim`, or None when
    another live process holds it. The claim ends with the block (or with the process)."""
    fd = _try_flock(group_dir(out, key) / "claim", blocking=False)
    if fd is None:
        yield None
        return
    claim = Claim(out, key, fd)
    try:
        yield claim
    finally:
        claim.release()


def claim_holder(out: Path, key: str) -> dict | None:
    """The owner record of the live process that holds group `key`'s claim, or None when
    nobody does. Testing takes the lock for an instant when it is free."""
    path = group_dir(out, key) / "claim"
    if not path.exists():
        return None
    fd = _try_flock(path, blocking=False)
    if fd is not None:
        os.close(fd)
        return None
    try:
        return json.loads(path.read_text() or "{}")
    except (OSError, json.JSONDecodeError):
        return {}


def work_records(out: Path) -> list[dict]:
    """The JSON records of every group in DIR/.work, each with its group's `key` and its `kind`:
    'group' (group.json: what the group is, its `run_ids`) or 'slurm' (slurm.json: the job
    submitted for it). Unreadable records are skipped."""
    records = []
    for path in sorted((Path(out) / WORK).glob("*/*.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(rec, dict):
            records.append({**rec, "key": path.parent.name, "kind": path.stem})
    return records


def live_run_claims(out: Path, records: list[dict], skip_key: str = "") -> dict[str, dict]:
    """run id -> the holder of a live claim on a group that trains it (a group record of
    `work_records` listing the run), with that group's `key`, the group `skip_key` left out.
    By run, not by group: a group run with `--seeds` (seed 2 alone) is a group of its own
    beside the scale's group of the same runs."""
    holders: dict[str, dict] = {}
    for rec in records:
        if rec["kind"] != "group" or rec["key"] == skip_key:
            continue
        if (holder := claim_holder(out, rec["key"])) is not None:
            for run_id in rec.get("run_ids", []):
                holders.setdefault(run_id, {**holder, "key": rec["key"]})
    return holders


@contextlib.contextmanager
def store_lock(out: Path) -> Iterator[None]:
    """Hold the store's lock (blocking) for the block: appends to the consolidated tables are
    serialised by it."""
    fd = _try_flock(Path(out) / ".lock", blocking=True)
    try:
        yield
    finally:
        os.close(fd)

"""Parked checkpoints: a store's mid-run checkpoints in a folder that version control carries.

A group's checkpoint lives in DIR/.work/<key>/checkpoint/, machine-local scratch that a clone
does not have, so a group longer than one machine's session would start over on the next
machine. `park` copies the newest complete checkpoint of every group still unfinished into

    DIR/checkpoints/<key>/checkpoint/<intervals>/   the orbax save, byte for byte
    DIR/checkpoints/<key>/parked.json               the group (label, run ids, seeds), the
                                                    intervals saved, when and on what CPU

which is committed with the store; `unpark` (and `vebench run`, before it trains a group, see
`vebench.group`) copies it back into DIR/.work where it is newer than the local one. The
checkpoint's own fingerprint (run ids and code commit) still decides whether a run resumes
from it. A parked checkpoint is removed once its group's runs are recorded (by the run that
records them, or by the next `park`).

A group resumed on another machine continues from the same state, but the continuation is
bit for bit an uninterrupted run's only on the same CPU (XLA compiles for the host), and its
phase times sum the hosts' times: its per-interval `host_gflops` metric and parked.json's
`host_cpu` say which hosts trained it.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import shutil
from pathlib import Path

from vebench import checkpoint, hostspeed, locks, results

PARKED = "checkpoints"  # DIR/checkpoints/<key>/: the parked checkpoint of one group
RECORD = "parked.json"
COPY_TRIES = 3  # a training that saves while we copy deletes the step we copy: take the newer


@dataclasses.dataclass
class Parked:
    """One group's parked checkpoint: its key in DIR/.work and DIR/checkpoints, its label,
    the intervals it holds and its size in bytes."""

    key: str
    label: str
    intervals: int
    nbytes: int

    def line(self, verb: str) -> str:
        return (
            f"{verb} {self.label} ({self.key}): checkpoint after interval {self.intervals}, "
            f"{self.nbytes / 1e6:.1f} MB"
        )


def parked_dir(out: Path, key: str) -> Path:
    """DIR/checkpoints/<key>/: where group `key`'s checkpoint is parked."""
    return Path(out) / PARKED / key


def _group_record(work: Path) -> dict | None:
    """The group's group.json in its DIR/.work folder (written when it was claimed), or None."""
    try:
        return json.loads((work / "group.json").read_text())
    except (OSError, ValueError):
        return None


def _is_done(out: Path, run_ids: list[str]) -> bool:
    """Whether every run of `run_ids` is recorded in store `out` (complete or diverged)."""
    from vebench.group import DONE, run_status

    return bool(run_ids) and all(run_status(out, r) in DONE for r in run_ids)


def _copy_step(src: Path, dst: Path) -> int:
    """Copy the newest complete orbax step of checkpoint folder `src` into a fresh folder
    `dst` (nothing else of `src`: no temporary saves); returns its intervals, 0 if none."""
    for _ in range(COPY_TRIES):
        step = checkpoint.saved_intervals(src)
        if not step:
            return 0
        shutil.rmtree(dst, ignore_errors=True)
        try:
            shutil.copytree(src / str(step), dst / str(step))
        except (FileNotFoundError, shutil.Error):
            continue  # the training saved a newer step and removed this one
        if (dst / str(step) / "_CHECKPOINT_METADATA").exists():
            return step
    raise OSError(f"{src}: the checkpoint changed during {COPY_TRIES} copies; park it again")


def _copy_if_newer(src: Path, dst: Path) -> int:
    """Put the newest save of checkpoint folder `src` at checkpoint folder `dst` if it is
    newer than `dst`'s (through `.<dst>.tmp` beside it and `_replace`); returns its
    intervals, 0 if nothing was copied."""
    if checkpoint.saved_intervals(src) <= checkpoint.saved_intervals(dst):
        return 0
    tmp = dst.with_name(f".{dst.name}.tmp")
    step = _copy_step(src, tmp)
    if step:
        _replace(tmp, dst)
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return step


def _replace(tmp: Path, final: Path) -> None:
    """Put folder `tmp` at `final`, dropping what was there: after a crash either the old
    folder or the new one is at `final` (an `.old` or `.tmp` beside it is debris)."""
    old = final.with_name(f".{final.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def park(out: Path) -> tuple[list[Parked], list[str]]:
    """Park the newest checkpoint of every unfinished group in store `out` (a group's parked
    copy is replaced only by a newer one) and remove the parked checkpoints of groups now
    done. Returns (parked now, labels of the parked checkpoints removed)."""
    out = Path(out)
    parked = []
    for work in sorted((out / locks.WORK).glob("[!.]*")):
        local = checkpoint.saved_intervals(work / checkpoint.CHECKPOINT_DIR)
        group = _group_record(work)
        if not local or group is None or _is_done(out, group["run_ids"]):
            continue
        target = parked_dir(out, work.name)
        if local <= checkpoint.saved_intervals(target / checkpoint.CHECKPOINT_DIR):
            continue
        tmp = target.with_name(f".{target.name}.tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        step = _copy_step(work / checkpoint.CHECKPOINT_DIR, tmp / checkpoint.CHECKPOINT_DIR)
        if not step:
            shutil.rmtree(tmp, ignore_errors=True)
            continue
        record = {
            "label": group.get("label", work.name),
            "run_ids": group["run_ids"],
            "seeds": group.get("seeds", []),
            "suite": group.get("suite", ""),
            "scale": group.get("scale", ""),
            "intervals": step,
            "parked_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "host_cpu": hostspeed.cpu_model(),
        }
        results.atomic_write(tmp / RECORD, json.dumps(record, indent=1) + "\n")
        _replace(tmp, target)
        parked.append(Parked(work.name, record["label"], step, _size(target)))
    return parked, prune(out)


def prune(out: Path) -> list[str]:
    """Remove the parked checkpoints of store `out` whose groups' runs are all recorded;
    returns their labels."""
    removed = []
    for target in sorted((Path(out) / PARKED).glob("[!.]*")):
        record = read_record(target)
        if record is not None and _is_done(out, record["run_ids"]):
            shutil.rmtree(target)
            removed.append(record["label"])
    return removed


def read_record(target: Path) -> dict | None:
    """parked.json of the parked checkpoint folder `target`, or None (none, or unreadable:
    a folder left by a crash while parking)."""
    try:
        return json.loads((target / RECORD).read_text())
    except (OSError, ValueError):
        return None


def _open_records(out: Path):
    """(folder, parked.json) of every parked checkpoint of store `out` whose group's runs are
    not all recorded."""
    for target in sorted((Path(out) / PARKED).glob("[!.]*")):
        record = read_record(target)
        if record is not None and not _is_done(out, record["run_ids"]):
            yield target, record


def waiting(out: Path) -> list[str]:
    """A line per parked checkpoint of store `out` whose group is not yet recorded, for
    `vebench status`: what it is, how far it got, when and on what CPU it was parked."""
    lines = []
    for _, record in _open_records(out):
        seeds = ", ".join(map(str, record.get("seeds", [])))
        lines.append(
            f"  parked: {record['label']} (seeds {seeds}): checkpoint after interval "
            f"{record['intervals']}, "
            f"parked {record['parked_at']} on {record['host_cpu']} (vebench run resumes it)"
        )
    return lines


def unpark_group(out: Path, key: str) -> int:
    """Copy group `key`'s parked checkpoint into DIR/.work/<key>/checkpoint if it is newer
    than the one there (which it replaces); returns the intervals copied, 0 if none."""
    return _copy_if_newer(
        parked_dir(out, key) / checkpoint.CHECKPOINT_DIR,
        locks.group_dir(out, key) / checkpoint.CHECKPOINT_DIR,
    )


def unpark(out: Path) -> list[Parked]:
    """Copy every parked checkpoint of store `out` of a group not yet done into DIR/.work
    where it is newer than the local one (for a `vebench run` of a version without parking,
    or to resume by hand)."""
    out = Path(out)
    restored = []
    for target, record in _open_records(out):
        step = unpark_group(out, target.name)
        if step:
            restored.append(Parked(target.name, record["label"], step, _size(target)))
    return restored


def discard(out: Path, key: str) -> None:
    """Remove group `key`'s parked checkpoint (its runs are recorded)."""
    shutil.rmtree(parked_dir(out, key), ignore_errors=True)


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())

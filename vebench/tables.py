"""The store's consolidated tables, DIR/runs.csv and DIR/metrics.csv, kept by appending.

The per-run files (DIR/runs/<id>.json, DIR/metrics/<id>.csv) are the store; the two tables are
their concatenation, for reading with any CSV tool. Writers append each finished run's rows
under the store's lock (`vebench.locks.store_lock`), so the cost of keeping them is linear in
the work done, not in the size of the store, and any number of writers can share a store.

DIR/.tables.log records, one JSON line per consolidated run, its run id, its metrics file's
SHA-256, and the byte length and inode of each table after its rows were appended. It is
appended after the tables (and each is fsynced first), so its last line always names a
consistent prefix of both: a writer killed in the middle of an append leaves bytes past that
prefix, which the next append cuts off before writing. A run already consolidated with the
same checksum is not appended again (no duplicate rows). The writer rebuilds both tables from
the per-run files that pass their checks (`rebuild`) instead when a run comes back with another
checksum (a damaged run retrained), a table is shorter than the log says or was replaced
(another inode: a rebuild killed half way, or a writer of older code that rewrites it whole),
or a run row has a column the table's header lacks.

While writers are active, a reader of a table may see a last line that is still being written;
vebench's own readers read the per-run files (`vebench.results.read_store`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from pathlib import Path

from vebench import locks, results

LOG = ".tables.log"
RUNS, METRICS = "runs.csv", "metrics.csv"


def _cell(value) -> str:
    """A runs-table cell as pandas writes it: None and NaN empty, the rest as str()."""
    missing = value is None or (isinstance(value, float) and math.isnan(value))
    text = "" if missing else str(value)
    if any(c in text for c in ',"\n\r'):
        text = '"' + text.replace('"', '""') + '"'
    return text


def runs_header(rows: list[dict]) -> list[str]:
    """The runs table's columns: the identity columns first, then every other one sorted."""
    names = set().union(*(r.keys() for r in rows))
    first = [c for c in results.RUN_COLUMNS_FIRST if c in names] or list(results.RUN_COLUMNS_FIRST)
    return first + sorted(names - set(first))


def _line(row: dict, header: list[str]) -> bytes:
    return (",".join(_cell(row.get(c)) for c in header) + "\n").encode()


def _metrics_body(raw: bytes) -> bytes:
    """A per-run metrics file without its header line (the table has one header)."""
    return raw.split(b"\n", 1)[1] if b"\n" in raw else b""


def _read_log(out: Path) -> tuple[list[dict], int]:
    """The log's entries up to its first line that is not a complete entry (a killed writer's
    torn last line), and the byte length of that valid prefix."""
    path = out / LOG
    if not path.is_file():
        return [], 0
    entries, valid = [], 0
    raw = path.read_bytes()
    for line in raw.split(b"\n")[:-1]:  # the last piece is empty or a torn line
        try:
            entry = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            break
        entries.append(entry)
        valid += len(line) + 1
    return entries, valid


def _header_of(path: Path) -> list[str]:
    with open(path, "rb") as f:
        return f.readline().decode().rstrip("\n").split(",")


def rebuild(out: Path) -> None:
    """Write both tables and the log afresh from the per-run files that pass their checks
    (cost: the whole store). Call with the store lock held."""
    out = Path(out)
    store = results.read_store(out)
    ids = sorted(store.rows)
    header = runs_header([store.rows[i] for i in ids])
    runs = [(",".join(header) + "\n").encode()]
    metrics = [(",".join(results.METRIC_COLUMNS) + "\n").encode()]
    log, runs_end, metrics_end = [], len(runs[0]), len(metrics[0])
    for run_id in ids:
        raw = (out / "metrics" / f"{run_id}.csv").read_bytes()
        runs.append(_line(store.rows[run_id], header))
        metrics.append(_metrics_body(raw))
        runs_end += len(runs[-1])
        metrics_end += len(metrics[-1])
        log.append((run_id, store.rows[run_id], runs_end, metrics_end))
    results.atomic_write(out / RUNS, b"".join(runs))
    results.atomic_write(out / METRICS, b"".join(metrics))
    inodes = _inodes(out)
    # An empty store's log still needs one entry: the tables' inodes and header lengths.
    log = log or [("", {}, runs_end, metrics_end)]
    results.atomic_write(out / LOG, b"".join(_entry(*e, inodes) for e in log))


def _inodes(out: Path) -> tuple[int, int]:
    return (out / RUNS).stat().st_ino, (out / METRICS).stat().st_ino


def _entry(run_id: str, row: dict, runs_end: int, metrics_end: int, inodes) -> bytes:
    entry = {
        "run_id": run_id,
        "sha": row.get("metrics_sha256", ""),
        "runs_end": runs_end,
        "metrics_end": metrics_end,
        "runs_ino": inodes[0],
        "metrics_ino": inodes[1],
    }
    return json.dumps(entry).encode() + b"\n"


def _append(path: Path, data: bytes) -> int:
    """Append `data` to `path`, fsynced; returns the file's new length."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, data)
        os.fsync(fd)
        return os.fstat(fd).st_size
    finally:
        os.close(fd)


def append_runs(out: Path, run_ids: Iterable[str]) -> None:
    """Add runs `run_ids` of store `out` to its tables (those not in them yet), under the store
    lock; runs whose files fail their check are left out. Cost: the runs added."""
    out = Path(out)
    with locks.store_lock(out):
        try:
            _append_locked(out, list(run_ids))
        except _Rebuild:
            rebuild(out)


class _Rebuild(Exception):
    """The tables cannot be extended consistently; rebuild them."""


def _append_locked(out: Path, run_ids: list[str]) -> None:
    log, log_valid = _read_log(out)
    runs_path, metrics_path = out / RUNS, out / METRICS
    if not log or not runs_path.is_file() or not metrics_path.is_file():
        raise _Rebuild
    last = log[-1]
    runs_end, metrics_end = last["runs_end"], last["metrics_end"]
    inodes = _inodes(out)
    if inodes != (last.get("runs_ino"), last.get("metrics_ino")):
        raise _Rebuild  # replaced since the log's last entry
    if runs_path.stat().st_size < runs_end or metrics_path.stat().st_size < metrics_end:
        raise _Rebuild  # cut by someone else
    header = _header_of(runs_path)
    known = {e["run_id"]: e["sha"] for e in log if e["run_id"]}
    new = []
    for run_id in dict.fromkeys(run_ids):
        loaded = results.read_checked_run(out, run_id)
        if loaded is None:
            continue
        row, raw = loaded
        if run_id in known:
            if known[run_id] != row.get("metrics_sha256", ""):
                raise _Rebuild  # retrained with other numbers: its old rows must go
            continue
        if set(row) - set(header):
            raise _Rebuild
        new.append((run_id, row, raw))
    if not new:
        return
    # Bytes past the log's last entry are a killed writer's partial append.
    for path, end in ((runs_path, runs_end), (metrics_path, metrics_end)):
        if path.stat().st_size != end:
            os.truncate(path, end)
    entries = []
    for run_id, row, raw in new:
        runs_end = _append(runs_path, _line(row, header))
        metrics_end = _append(metrics_path, _metrics_body(raw))
        entries.append(_entry(run_id, row, runs_end, metrics_end, inodes))
    if (out / LOG).stat().st_size != log_valid:
        os.truncate(out / LOG, log_valid)  # a torn last line
    _append(out / LOG, b"".join(entries))

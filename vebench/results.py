"""The results store: one directory, crash-safe writes, one tidy DataFrame on load.

Layout of a results directory DIR:

    DIR/runs/<run_id>.json      one row of the runs table: spec, seed, status, provenance, times
    DIR/metrics/<run_id>.csv    tidy rows: run_id, env_step, metric, value
    DIR/runs.csv, DIR/metrics.csv   the consolidated tables, appended as runs finish
                                (`vebench.tables`; any number of writers, see `vebench.locks`)
    DIR/.work/<group>/          a seed group's claim, staging, checkpoint and Slurm job record
    DIR/checkpoints/<group>/    its checkpoint parked for a clone to resume (`vebench.parking`)

Every file is written to a temporary name and renamed into place (atomic on POSIX), and a run's
metrics are written before its row, so a run is complete exactly when its row exists. A crash or
kill at any moment leaves every earlier run intact and readable.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
import secrets
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from vebench import hostspeed, placement
from vebench.outputs import WriteError

RUN_COLUMNS_FIRST = (
    "run_id",
    "seed",
    "method",
    "env",
    "agent",
    "expansion",
    "model",
    "horizon",
    "particles",
    "status",
    "final_return",
)
METRIC_COLUMNS = ("run_id", "env_step", "metric", "value")
# A run's phases, each summed over the programs that trained it (a resumed run's restored from
# its checkpoint); the split phases of `profile_phases` are parts of train_s and not listed.
PHASE_COLUMNS = ("prefill_s", "train_s", "evaluate_s", "target_variance_s")
PACKAGES = ("jax", "jaxlib", "brax", "flax", "optax")


def atomic_write(path: Path, content: str | bytes) -> None:
    """Write `content` to `path` through a temporary file renamed into place: readers see the
    old file or the new one, never a part. The file gets the process umask's mode, as any file
    it creates. A failure (e.g. a full disk) raises `WriteError` naming the path."""
    path = Path(path)
    data = content.encode() if isinstance(content, str) else content
    tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise WriteError(path, exc) from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise


def source_commit() -> str:
    """The git commit of the running code (with '-dirty' for uncommitted changes), or
    'unknown (...)' with the reason: an installed package is not a git checkout, and a checkout
    that merely encloses the install (a virtual environment inside a repository) is not its
    source."""
    repo = Path(__file__).resolve().parent.parent

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=repo, capture_output=True, text=True, timeout=10
        ).stdout.strip()

    try:
        top = git("rev-parse", "--show-toplevel")
        if not top or Path(top).resolve() != repo:
            return "unknown (installed package: not a git checkout)"
        commit = git("rev-parse", "HEAD") or "unknown (git rev-parse failed)"
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError) as exc:
        return f"unknown (git not available: {type(exc).__name__})"
    return commit + ("-dirty" if dirty and not commit.startswith("unknown") else "")


def provenance() -> dict[str, Any]:
    """Git commit (`source_commit`), package versions, device, host, and the cores and XLA
    flags the process trained with (`vebench.placement.record`)."""
    import jax

    commit = source_commit()
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "missing"
    device = jax.devices()[0]
    return {
        "git_commit": commit,
        "versions": json.dumps(versions, sort_keys=True),
        "device": f"{device.platform}:{getattr(device, 'device_kind', device.platform)}",
        "host_cpu": hostspeed.cpu_model(),
        "host_cores": os.cpu_count() or 0,
        **placement.record(),
    }


@dataclasses.dataclass(frozen=True)
class Damage:
    """A run of the store that failed its check: left out of everything, retrained by the next
    `vebench run` of its suite."""

    run_id: str
    file: str  # relative to the store
    reason: str

    def line(self) -> str:
        return f"run {self.run_id} damaged ({self.file}: {self.reason})"


@dataclasses.dataclass(frozen=True)
class StoreContents:
    """The runs of a store that pass their checks (rows and metrics by run id) and the ones
    that do not."""

    rows: dict[str, dict]
    metrics: dict[str, pd.DataFrame]
    damaged: list[Damage]


def _checked_metrics(run_id: str, row: dict, path: Path, raw: bytes | None = None) -> pd.DataFrame:
    """The run's metrics, or ValueError saying why they cannot be trusted. The row records the
    metrics file's row count and SHA-256 (written after the file, so a row vouches for the
    file); rows of older stores without them are checked for being a parseable, numeric
    table of that run."""
    if raw is None:
        if not path.is_file():
            raise ValueError("metrics file missing")
        raw = path.read_bytes()
    if "metrics_sha256" in row and hashlib.sha256(raw).hexdigest() != row["metrics_sha256"]:
        raise ValueError("metrics file does not match the checksum in its run record")
    try:
        table = pd.read_csv(io.BytesIO(raw), dtype={"run_id": str})
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise ValueError(f"metrics file unreadable ({type(exc).__name__})") from None
    if list(table.columns) != list(METRIC_COLUMNS):
        raise ValueError(
            f"metrics columns {list(table.columns)[:4]}; expected {list(METRIC_COLUMNS)}"
        )
    if "metrics_rows" in row and len(table) != row["metrics_rows"]:
        raise ValueError(f"{len(table)} metric rows; its run record says {row['metrics_rows']}")
    numeric = table[["env_step", "value"]].apply(pd.to_numeric, errors="coerce")
    if numeric.env_step.isna().any() or (table.value.notna() & numeric.value.isna()).any():
        raise ValueError("non-numeric steps or values")
    if (table.run_id != run_id).any():
        raise ValueError("rows of another run")
    return table.assign(env_step=numeric.env_step.astype("int64"), value=numeric.value)


def read_checked_run(out: Path, run_id: str) -> tuple[dict, bytes] | None:
    """One run's record and metrics file (bytes) when both pass the store's check, else None
    (not recorded, or damaged). Reads that run's two files only, each once."""
    try:
        row = json.loads((Path(out) / "runs" / f"{run_id}.json").read_text())
        path = Path(out) / "metrics" / f"{run_id}.csv"
        raw = path.read_bytes()
        if not isinstance(row, dict):
            return None
        _checked_metrics(run_id, row, path, raw)
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return row, raw


def read_store(out: Path) -> StoreContents:
    """Every run record of the store at `out`, each checked against its metrics file; nothing
    here raises on a damaged file."""
    out = Path(out)
    rows, metrics, damaged = {}, {}, []
    for path in sorted((out / "runs").glob("*.json")):
        run_id = path.stem
        try:
            row = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            damaged.append(
                Damage(run_id, f"runs/{path.name}", f"unreadable run record ({type(exc).__name__})")
            )
            continue
        if not isinstance(row, dict) or row.get("run_id") != run_id:
            damaged.append(Damage(run_id, f"runs/{path.name}", "not a run record of this id"))
            continue
        try:
            table = _checked_metrics(run_id, row, out / "metrics" / f"{run_id}.csv")
        except (OSError, ValueError) as exc:
            damaged.append(Damage(run_id, f"metrics/{run_id}.csv", str(exc)))
            continue
        rows[run_id], metrics[run_id] = row, table
    return StoreContents(rows, metrics, damaged)


# Bytes a run writes, estimated from stores of this code: a run record of about 3 kB, and per
# evaluation interval about 30 metrics of about 40 bytes each (the target analysis adds three
# per horizon); the consolidated tables hold all of it once more.
RECORD_BYTES, METRIC_ROW_BYTES, METRICS_PER_INTERVAL = 4_000, 45, 30


def estimated_bytes(spec, runs: int) -> int:
    """What `runs` runs of `spec` write into a store, consolidated tables included."""
    per_interval = METRICS_PER_INTERVAL + 3 * len(spec.tv_horizons)
    per_run = RECORD_BYTES + spec.evals * per_interval * METRIC_ROW_BYTES
    return 2 * runs * per_run


def completed_run_ids(out: Path) -> set[str]:
    """Ids of the runs of `out` that are recorded and pass their checks (damaged runs are not
    complete: the next `vebench run` retrains them)."""
    return set(read_store(out).rows)


def write_run(out: Path, row: dict[str, Any], metrics: pd.DataFrame) -> None:
    """Store one run: its metric rows first, then its runs-table row, which records the metrics
    file's row count and SHA-256. `metrics` has the columns `METRIC_COLUMNS`. Call
    `consolidate` once the runs of a group are written."""
    out = Path(out)
    run_id = row["run_id"]
    text = metrics[list(METRIC_COLUMNS)].to_csv(index=False)
    atomic_write(out / "metrics" / f"{run_id}.csv", text)
    row = {
        **row,
        "metrics_rows": len(metrics),
        "metrics_sha256": hashlib.sha256(text.encode()).hexdigest(),
    }
    atomic_write(out / "runs" / f"{run_id}.json", json.dumps(row, sort_keys=True, default=str))


def copy_run(src: Path, dst: Path, run_id: str) -> None:
    """Copy one complete run from store `src` to store `dst`, in the store's order (metrics,
    then row), each file atomically and byte for byte."""
    for kind, suffix in (("metrics", ".csv"), ("runs", ".json")):
        path = Path(src) / kind / f"{run_id}{suffix}"
        atomic_write(Path(dst) / kind / path.name, path.read_bytes())


def read_table(path: Path) -> pd.DataFrame:
    """A CSV table of the store (a run's metrics, runs.csv, metrics.csv) with its run ids as
    text: read as numbers, an id like '45800455e499' would become a float."""
    return pd.read_csv(path, dtype={"run_id": str})


def runs_frame(rows: list[dict]) -> pd.DataFrame:
    """Run records as the runs table: identity columns first, the rest sorted."""
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=list(RUN_COLUMNS_FIRST))
    first = [c for c in RUN_COLUMNS_FIRST if c in df.columns]
    return df[first + sorted(c for c in df.columns if c not in first)]


def metrics_frame(tables: list[pd.DataFrame]) -> pd.DataFrame:
    """Runs' metric tables as one tidy table (`METRIC_COLUMNS`)."""
    if not tables:
        return pd.DataFrame(columns=list(METRIC_COLUMNS))
    return pd.concat(tables, ignore_index=True)


def load_runs(out: Path) -> pd.DataFrame:
    """The runs table (one row per complete, undamaged run), empty if there is none."""
    return runs_frame(list(read_store(out).rows.values()))


def load_metrics(out: Path) -> pd.DataFrame:
    """Tidy metric rows of every complete, undamaged run (metrics of runs without a row, i.e.
    in flight, are ignored)."""
    return metrics_frame(list(read_store(out).metrics.values()))


def consolidate(out: Path, run_ids: list[str] | None = None) -> None:
    """Bring DIR/runs.csv and DIR/metrics.csv up to date (`vebench.tables`): append runs
    `run_ids` (cost: those runs), or with None rebuild both from every per-run file that
    passes its check (cost: the store). Safe beside other writers of the store."""
    from vebench import locks, tables

    if run_ids is not None:
        tables.append_runs(out, run_ids)
        return
    with locks.store_lock(Path(out)):
        tables.rebuild(Path(out))

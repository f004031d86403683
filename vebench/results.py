"""The results store: one directory, crash-safe writes, one tidy DataFrame on load.

Layout of a results directory DIR:

    DIR/runs/<run_id>.json      one row of the runs table: spec, seed, status, provenance, times
    DIR/metrics/<run_id>.csv    tidy rows: run_id, env_step, metric, value
    DIR/runs.csv, DIR/metrics.csv   the consolidated tables, rebuilt after each seed group

Every file is written to a temporary name and renamed into place (atomic on POSIX), and a run's
metrics are written before its row, so a run is complete exactly when its row exists. A crash or
kill at any moment leaves every earlier run intact and readable.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

RUN_COLUMNS_FIRST = ("run_id", "seed", "method", "env", "agent", "expansion", "model", "horizon",
                     "particles", "status", "final_return")
METRIC_COLUMNS = ("run_id", "env_step", "metric", "value")
PACKAGES = ("jax", "jaxlib", "brax", "flax", "optax")
_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: Path, content: str | bytes) -> None:
    """Write `content` to `path` through a temporary file renamed into place: readers see the
    old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if isinstance(content, bytes) else "w") as f:
            f.write(content)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)   # mkstemp makes files private (0600); a result is not
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def provenance() -> dict[str, Any]:
    """Git commit (with a '-dirty' suffix for uncommitted changes), package versions, device."""
    import jax

    repo = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True,
                                text=True, timeout=10).stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=repo, capture_output=True, text=True, timeout=10).stdout.strip()
        commit += "-dirty" if dirty and commit != "unknown" else ""
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "missing"
    device = jax.devices()[0]
    return {"git_commit": commit, "versions": json.dumps(versions, sort_keys=True),
            "device": f"{device.platform}:{getattr(device, 'device_kind', device.platform)}",
            "host_cpu": platform.processor() or platform.machine()}


def completed_run_ids(out: Path) -> set[str]:
    """Ids of runs whose row exists in `out`."""
    return {p.stem for p in (Path(out) / "runs").glob("*.json")}


def write_run(out: Path, row: dict[str, Any], metrics: pd.DataFrame) -> None:
    """Store one run: its metric rows first, then its runs-table row. `metrics` has the columns
    `METRIC_COLUMNS`. Call `consolidate` once the runs of a group are written."""
    out = Path(out)
    run_id = row["run_id"]
    atomic_write(out / "metrics" / f"{run_id}.csv", metrics[list(METRIC_COLUMNS)].to_csv(index=False))
    atomic_write(out / "runs" / f"{run_id}.json", json.dumps(row, sort_keys=True, default=str))


def copy_run(src: Path, dst: Path, run_id: str) -> None:
    """Copy one complete run from store `src` to store `dst`, in the store's order (metrics,
    then row), each file atomically and byte for byte."""
    for kind, suffix in (("metrics", ".csv"), ("runs", ".json")):
        path = Path(src) / kind / f"{run_id}{suffix}"
        atomic_write(Path(dst) / kind / path.name, path.read_text())


def read_table(path: Path) -> pd.DataFrame:
    """A CSV table of the store (a run's metrics, runs.csv, metrics.csv) with its run ids as
    text: read as numbers, an id like '45800455e499' would become a float."""
    return pd.read_csv(path, dtype={"run_id": str})


def load_runs(out: Path) -> pd.DataFrame:
    """The runs table (one row per completed run), empty if there is none."""
    rows = [json.loads(p.read_text()) for p in sorted((Path(out) / "runs").glob("*.json"))]
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=list(RUN_COLUMNS_FIRST))
    first = [c for c in RUN_COLUMNS_FIRST if c in df.columns]
    return df[first + sorted(c for c in df.columns if c not in first)]


def load_metrics(out: Path) -> pd.DataFrame:
    """Tidy metric rows of every completed run (rows of runs without a runs row are ignored)."""
    done = completed_run_ids(out)
    frames = [read_table(p) for p in sorted((Path(out) / "metrics").glob("*.csv"))
              if p.stem in done]
    if not frames:
        return pd.DataFrame(columns=list(METRIC_COLUMNS))
    return pd.concat(frames, ignore_index=True)


def consolidate(out: Path) -> None:
    """Rebuild DIR/runs.csv and DIR/metrics.csv from the per-run files."""
    out = Path(out)
    atomic_write(out / "runs.csv", load_runs(out).to_csv(index=False))
    atomic_write(out / "metrics.csv", load_metrics(out).to_csv(index=False))

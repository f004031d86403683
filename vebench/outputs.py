"""Output locations checked before any work starts, and write errors turned into one line.

`check_dir` and `check_file` are called by the CLI before training or reading anything: a
location that cannot be created or written, or whose filesystem has less free space than the
work will write, is refused there (exit status 2, nothing written). A write that still fails
later (a disk that fills up mid-run) raises `WriteError` with the path and the reason; the CLI
prints it on one line and exits with `WRITE_ERROR_EXIT`. The store's files are written
atomically (`vebench.results.atomic_write`), so what was written before stays whole.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

WRITE_ERROR_EXIT = 3


class OutputError(ValueError):
    """An output location that cannot take the work; the message names it and why."""


class WriteError(OSError):
    """A write that failed after the checks (e.g. the disk filled up); one line."""

    def __init__(self, path: Path, error: OSError):
        reason = os.strerror(error.errno) if error.errno else str(error)
        super().__init__(error.errno, f"could not write {str(path)!r}: {reason}")
        self.path = path

    def __str__(self) -> str:
        return self.strerror


def _existing_ancestor(path: Path) -> Path:
    """The nearest ancestor of `path` (itself included) that exists."""
    path = Path(os.path.abspath(path))
    while not path.exists():
        path = path.parent
    return path


def _probe(directory: Path) -> str | None:
    """None if a file can be created and removed in `directory`, else the reason."""
    try:
        fd, name = tempfile.mkstemp(dir=directory, prefix=".vebench-probe-")
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        return os.strerror(exc.errno) if exc.errno else str(exc)
    return None


def _check_space(where: Path, needed_bytes: int, option: str, path: Path) -> None:
    free = shutil.disk_usage(where).free
    if needed_bytes > free:
        raise OutputError(
            f"{option} {str(path)!r}: {needed_bytes / 1e6:.1f} MB needed, "
            f"{free / 1e6:.1f} MB free; allowed: a location with enough space"
        )


def _check_under(directory: Path, option: str, target: Path, needed_bytes: int) -> None:
    """Raise `OutputError` unless `directory` (where `target` goes) can be created and
    written with `needed_bytes` free."""
    ancestor = _existing_ancestor(directory)
    if not ancestor.is_dir():
        what = (
            "is a file"
            if ancestor == Path(os.path.abspath(target))
            else f"is under {str(ancestor)!r}, which is a file"
        )
        raise OutputError(
            f"{option} {str(target)!r} {what}; allowed: a directory (new or existing)"
        )
    reason = _probe(ancestor)
    if reason is not None:
        raise OutputError(
            f"{option} {str(target)!r} cannot be written ({str(ancestor)!r}: "
            f"{reason}); allowed: a writable directory"
        )
    _check_space(ancestor, needed_bytes, option, target)


def check_dir(path: Path, option: str, needed_bytes: int = 0) -> None:
    """Raise `OutputError` unless `path` is, or can become, a writable directory with
    `needed_bytes` free. Creates nothing."""
    _check_under(Path(path), option, Path(path), needed_bytes)


def check_file(path: Path, option: str, needed_bytes: int = 0) -> None:
    """Raise `OutputError` unless the file `path` can be written (created or replaced)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{option} {str(path)!r} is a directory; allowed: a file path")
    _check_under(path.parent, option, path, needed_bytes)

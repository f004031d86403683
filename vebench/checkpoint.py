"""Mid-run checkpoints of a seed group: its whole training state, saved with orbax-checkpoint.

A checkpoint is taken at the end of a log interval: the `TrainState` of every seed (networks,
optimiser states, replay, environment states, learned model, PRNG keys, counters; leading seed
axis), the metric rows of the intervals so far ([intervals, seeds] arrays) and a small JSON
record (intervals done, phase times, the group's fingerprint). A run resumed from it continues
with the next interval's program on the same state, so its metrics equal those of a run that
was never interrupted (on CPU bit for bit; the time_* metrics are wall-clock and are not).

orbax writes a checkpoint to a temporary directory and renames it into place, so a kill while
saving leaves the previous checkpoint; only the newest is kept. A checkpoint whose fingerprint
(spec, seeds, code commit) differs from the run's is ignored: a changed spec or code never
resumes from another's state (it is deleted, and this run checkpoints afresh).

A checkpoint may also carry a stop time (`vebench run --stop-after`): before each interval the
training asks `stop_if_late` whether that interval, as long as the last one was, would end after
it; if so the state of the intervals done is saved and `StoppedForTime` ends the training.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

CHECKPOINT_DIR = "checkpoint"  # a group's checkpoints, in its folder of DIR/.work
_ACTIVE: TrainCheckpoint | None = None  # the checkpoint of the training now running, if any
# An interval is taken not to fit before the stop time unless this multiple of its expected
# length does: one group's intervals differ in length by up to 1.19x within a session
# (InvertedPendulum particles, SAC-AE learned H = 20 on one core: 711-844 s), and the save
# after the stop takes seconds.
STOP_MARGIN = 1.25
_now = time.time  # the clock `stop_if_late` reads (the tests set it)


class StoppedForTime(Exception):
    """The training stopped before interval `done` + 1: it was expected to take `expected_s`
    seconds and `left_s` were left before the stop time; the checkpoint in `directory` holds
    the `done` intervals before it. Picklable (a `--jobs` worker raises it to the runner)."""

    def __init__(self, done: int, expected_s: float, left_s: float, directory: str):
        super().__init__(done, expected_s, left_s, directory)
        self.done = done
        self.expected_s = expected_s
        self.left_s = left_s
        self.directory = directory

    def __str__(self) -> str:
        return (
            f"stopped before interval {self.done + 1}: expected to take {self.expected_s:.0f}s, "
            f"{max(self.left_s, 0):.0f}s left; checkpoint after interval {self.done} kept in "
            f"{self.directory}"
        )


class TrainCheckpoint:
    """Saving and restoring one seed group's training in `directory`, every `every` intervals
    (0: only when asked, `save_latest`). `fingerprint` identifies the group's computation.
    `stop_at`: the time (seconds since the epoch, `time.time`) by which the training is to have
    stopped (`stop_if_late`); None: no limit."""

    def __init__(self, directory: Path, every: int, fingerprint: str, stop_at: float | None = None):
        self.directory = Path(directory)
        self.every = every
        self.fingerprint = fingerprint
        self.stop_at = stop_at
        self._manager = None
        self._latest: tuple[int, Any, list[dict], dict] | None = None  # offered, maybe unsaved
        self.saved_at = 0  # intervals done in the newest checkpoint on disk
        self._saving = False
        self._announced = False  # an interrupt's line said where the checkpoint is
        self._stopping = False  # interrupted: `offer` takes no more states
        self._latest_is_last = False  # the newest offered state ends the training
        # A scheduler's signal may save from the interrupts watcher while training offers.
        self._lock = threading.RLock()

    def _mgr(self):
        if self._manager is None:
            import orbax.checkpoint as ocp

            self.directory.mkdir(parents=True, exist_ok=True)
            self._manager = ocp.CheckpointManager(
                self.directory.resolve(),
                options=ocp.CheckpointManagerOptions(
                    max_to_keep=1,
                    enable_async_checkpointing=False,
                    create=True,
                    cleanup_tmp_directories=True,  # a save cut off by a kill
                ),
            )
        return self._manager

    def restore(self, abstract_state) -> tuple[int, Any, list[dict], dict] | None:
        """(intervals done, state, metric rows per interval, record) of the newest checkpoint
        of this fingerprint, or None. `abstract_state`: the state's shapes and dtypes."""
        import orbax.checkpoint as ocp

        if not self.directory.is_dir():
            return None
        mgr = self._mgr()
        step = mgr.latest_step()
        if step is None:
            return None
        record = mgr.restore(step, args=ocp.args.Composite(record=ocp.args.JsonRestore()))["record"]
        if record.get("fingerprint") != self.fingerprint:
            self.discard()  # another computation's state (the code changed): start afresh
            return None
        restored = mgr.restore(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract_state),
                rows=ocp.args.StandardRestore(),
            ),
        )
        stacked = {k: np.asarray(v) for k, v in restored["rows"].items()}
        rows = [{k: v[i] for k, v in stacked.items()} for i in range(step)]
        self.saved_at = step
        return step, restored["state"], rows, record

    def offer(self, done: int, state, rows: list[dict], record: dict, last: bool) -> None:
        """The state after `done` intervals: kept for `save_latest`, and saved now when
        `done` is a multiple of `every` (not after the last interval: the run is written).
        Once an interrupt has saved the checkpoint (`active`), the training thread stops here
        for good, so that nothing after the signal is recorded."""
        with self._lock:
            stopping = self._stopping
            if not stopping:
                self._latest = (done, state, rows, record)
                self._latest_is_last = last
                if self.every and done % self.every == 0 and not last:
                    self.save_latest()
        if stopping:  # interrupted: record nothing more; the watcher ends the process
            threading.Event().wait()

    def stop_if_late(self, done: int, expected_s: float) -> None:
        """Before the interval after `done`, expected to take `expected_s` seconds: where
        `STOP_MARGIN` times that would end after `stop_at`, save the state of the `done`
        intervals (offered, or restored) and raise `StoppedForTime`."""
        if self.stop_at is None:
            return
        left = self.stop_at - _now()
        if STOP_MARGIN * expected_s <= left:
            return
        raise StoppedForTime(self.save_latest(), expected_s, left, str(self.directory))

    def save_latest(self) -> int:
        """Save the newest offered state if it is newer than the saved one; returns the
        intervals done in the checkpoint on disk."""
        import orbax.checkpoint as ocp

        with self._lock:
            if self._latest is None or self._latest[0] <= self.saved_at or self._saving:
                return self.saved_at  # (a signal during a save: that save is the newest)
            done, state, rows, record = self._latest
            stacked = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
            self._saving = True
            try:
                self._mgr().save(
                    done,
                    args=ocp.args.Composite(
                        state=ocp.args.StandardSave(state),
                        rows=ocp.args.StandardSave(stacked),
                        record=ocp.args.JsonSave({**record, "fingerprint": self.fingerprint}),
                    ),
                )
                self._mgr().wait_until_finished()
            finally:
                self._saving = False
            self.saved_at = done
            return done

    def save_for_interrupt(self) -> None:
        """Stop taking states (`offer`), save the newest unless it ends the training (its runs
        are being written), and say once where the checkpoint is kept (on fd 2: the main
        thread may hold sys.stderr's lock). The watcher and the main thread may both call it;
        either returns only once the line is written, as either may end the process next."""
        with self._lock:
            self._stopping = True
            if self._latest_is_last:
                return
            done = self.save_latest()
            if not done or self._announced:
                return
            self._announced = True
            # Written under the lock: the other caller, once it has the lock, may end the
            # process at once, and the line must be out by then.
            _say(f"checkpoint after interval {done} kept in {self.directory}: run again to resume")

    def close(self) -> None:
        """Release orbax's manager (its files stay)."""
        if self._manager is not None:
            self._manager.close()
            self._manager = None

    def discard(self) -> None:
        """Delete every checkpoint (the group's runs are recorded)."""
        with self._lock:  # not under a save
            self.close()
            shutil.rmtree(self.directory, ignore_errors=True)


def _say(line: str) -> None:
    """`line` on stderr through fd 2 (not sys.stderr, whose lock another thread may hold)."""
    with contextlib.suppress(OSError):
        os.write(2, f"{line}\n".encode())


def saved_intervals(directory: Path) -> int:
    """Intervals done in the newest checkpoint in `directory` (orbax names a finished save's
    folder by its step, here the intervals done, once it holds the save's metadata), 0 where
    there is none; read from the folder names alone, without orbax, for `vebench status`."""
    directory = Path(directory)
    if not directory.is_dir():
        return 0
    steps = [
        int(d.name)
        for d in directory.iterdir()
        if d.name.isdigit() and (d / "_CHECKPOINT_METADATA").exists()
    ]
    return max(steps, default=0)


@contextlib.contextmanager
def active(ckpt: TrainCheckpoint | None):
    """Make `ckpt` the one `save_active` saves while the block trains, and the one saved when
    the process is interrupted (Ctrl-C, SIGTERM): by the interrupts watcher as the signal
    arrives (the main thread may be inside an interval's program, `vebench.interrupts`), or by
    the main thread as the interrupt leaves the block, whichever comes first (the other finds
    it saved)."""
    global _ACTIVE
    from vebench import interrupts

    interrupts.on_signal(_save_interrupted)
    _ACTIVE = ckpt
    try:
        yield
    except KeyboardInterrupt:
        _save_interrupted()
        raise
    finally:
        _ACTIVE = None


def _save_interrupted() -> None:
    """The active checkpoint's `save_for_interrupt`, where one is active."""
    if _ACTIVE is not None:
        _ACTIVE.save_for_interrupt()


def save_active() -> int | None:
    """Save the running training's newest state now (from a scheduler's pre-emption or
    time-limit signal); returns the intervals saved, or None when nothing trains."""
    return None if _ACTIVE is None else _ACTIVE.save_latest()

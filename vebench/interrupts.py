"""Ctrl-C and SIGTERM end a command within seconds, even while a compiled program runs.

Python runs a signal's handler in the main thread between two bytecodes. A signal that arrives
while the main thread waits on an XLA program (one training interval: a minute on this CPU at
the cpu scale, more at the paper's budgets) is acted on only when that program returns, and an
interpreter that exits with a program still in flight waits for it as well: before this module,
`vebench run` printed its interrupted line and went on computing for minutes.

`interruptible(what)` wraps a command's long work. It points CPython's wakeup fd at a pipe:
the C-level handler writes the signal's number there at once, from whichever thread the kernel
chose, and a watcher thread reading the pipe starts a grace period. Within it the main thread
unwinds as usual (claims released) and `exit_interrupted` prints the line; a main thread still
blocked at its end is not waited for: the watcher prints the line and ends the process. Either
way the process ends with `os._exit`, as a SIGKILL would end it, and that is safe by design:
every store write is a rename of a complete file, a checkpoint counts only once orbax has
committed it, and a group's claim is a flock the kernel releases.

Before the grace the watcher runs the `on_signal` actions: a training process saves the state
of its last completed interval there (`vebench.checkpoint.active`), so Ctrl-C or a SIGTERM
loses at most the interval in flight. A runner waiting for its `--jobs` workers to save holds
the end off meanwhile (`exit_held`).

`terminate_at(when, line)` is a command's own time limit (`vebench run --stop-after`): at
`when` it writes `line` and sends the process SIGTERM, which then ends as above.

`act_at_once(sig)` uses the same watcher for a scheduler's signal whose Python handler must not
wait for the program either: submitit's SIGUSR2 handler (a Slurm job's time limit or
pre-emption) saves a checkpoint and requeues the job, and Slurm kills the job `--signal-delay`
seconds after the signal, which may be less than one training interval.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable

GRACE_S = 3.0  # the main thread's time to unwind before the watcher ends the process
HOLD_MAX_S = 120.0  # how long an `exit_held` block may delay that end beyond the grace
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}

_once = threading.Lock()  # the interrupted line is printed once, by whichever path is first
_actions: dict[int, Callable[[int], None]] = {}  # signal number -> what the watcher does
_on_signal: dict[Callable[[], None], None] = {}  # run by the watcher as SIGINT/SIGTERM arrive
_holds = 0  # `exit_held` blocks open
_holds_lock = threading.Lock()
_no_holds = threading.Event()
_no_holds.set()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Ctrl-C's KeyboardInterrupt is (batch schedulers
    and scripts send it; a process started without job control may also ignore SIGINT)."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


def signal_of(exc: KeyboardInterrupt) -> signal.Signals:
    return signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT


def exit_interrupted(sig: signal.Signals, what: str | None) -> None:
    """Print `interrupted (SIGNAME): what` on stderr (nothing where `what` is None: a worker,
    whose runner prints the line) and end the process with 130 (SIGINT) or 143 (SIGTERM)
    without waiting for programs still in flight. Never returns."""
    if _once.acquire(blocking=False):
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        if what is not None:
            with contextlib.suppress(OSError):  # not sys.stderr: the main thread may hold its lock
                os.write(2, f"interrupted ({sig.name}): {what}\n".encode())
        os._exit(EXIT_STATUS[sig])
    threading.Event().wait()  # the other path is printing the line and ending the process


def _watch(read_fd: int) -> None:
    while True:
        try:
            data = os.read(read_fd, 64)
        except OSError:
            return
        if not data:
            return
        for number in data:
            action = _actions.get(number)
            if action is not None:
                action(number)


@functools.cache
def _start_watcher() -> None:
    """Point CPython's wakeup fd at a pipe that one watcher thread reads (once per process;
    called from the main thread only, as `signal.set_wakeup_fd` requires)."""
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)  # set_wakeup_fd needs it; a full pipe only drops bytes
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    threading.Thread(target=_watch, args=(read_fd,), daemon=True, name="interrupts").start()


def on_signal(action: Callable[[], None]) -> None:
    """Have the watcher run `action` as soon as SIGINT or SIGTERM arrives, before the grace
    (once per process however often registered): to save what would be lost, while the main
    thread may still be inside a program. An action that raises is reported and skipped."""
    _on_signal[action] = None


@contextlib.contextmanager
def exit_held():
    """While the block runs, the watcher's end of the process waits (up to HOLD_MAX_S after
    the grace): for a main thread that is not blocked but waits on purpose, e.g. for its
    workers to save their checkpoints."""
    global _holds
    with _holds_lock:
        _holds += 1
        _no_holds.clear()
    try:
        yield
    finally:
        with _holds_lock:
            _holds -= 1
            if _holds == 0:
                _no_holds.set()


def _grace_then_exit(what: str | None) -> Callable[[int], None]:
    def act(number: int) -> None:
        for action in list(_on_signal):
            try:
                action()
            except Exception:
                traceback.print_exc()
        threading.Event().wait(GRACE_S)
        _no_holds.wait(HOLD_MAX_S)
        exit_interrupted(signal.Signals(number), what)

    return act


def _ends_the_process_after(handler) -> Callable[[int], None]:
    """The watcher's action for a signal whose Python handler is `handler`: run it here. A
    handler that calls `sys.exit` (submitit's, once it has requeued the job) ends the process
    with that status; one that raises anything else has its traceback printed and ends the
    process with status 1; one that returns leaves the process running (submitit's on a task
    of rank > 0)."""

    def act(number: int) -> None:
        try:
            handler(number, None)
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:
            traceback.print_exc()
            status = 1
        else:
            return
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        os._exit(status & 0xFF)

    return act


def _only_wakes_the_watcher(signum, frame) -> None:
    """The main thread's handler of a signal the watcher acts on: nothing (a Python handler
    must stay installed for CPython to write the signal to the wakeup fd)."""


def install(what: str | None, unwind: bool = True) -> None:
    """From the main thread, before a command's long work: SIGTERM raises `Terminated` as
    Ctrl-C raises KeyboardInterrupt, and both end the process within `GRACE_S` (after the
    `on_signal` actions, and any `exit_held` block) even if the main thread is blocked; `what`
    ends the interrupted line (what was kept, how to go on; None: no line). `unwind=False`
    (a pool's worker, whose main thread may wait for its next task in the pool's own code):
    nothing is raised in the main thread, the watcher alone acts and ends the process."""
    main_handler = _raise_terminated if unwind else _only_wakes_the_watcher
    signal.signal(signal.SIGTERM, main_handler)
    if not unwind:
        signal.signal(signal.SIGINT, _only_wakes_the_watcher)
    for sig in EXIT_STATUS:
        _actions[sig] = _grace_then_exit(what)
    _start_watcher()


def act_at_once(sig: signal.Signals) -> bool:
    """From the main thread: the Python handler set for `sig` (submitit's, in a Slurm job)
    runs in the watcher thread as soon as `sig` arrives, not when the main thread's program
    returns, and only there (the main thread's handler becomes a no-op, so it never runs
    twice); see `_ends_the_process_after` for how the process ends. Returns False, and changes
    nothing, where `sig` has no Python handler (the default or ignored)."""
    handler = signal.getsignal(sig)
    if not callable(handler):
        return False
    _actions[sig] = _ends_the_process_after(handler)
    signal.signal(sig, _only_wakes_the_watcher)
    _start_watcher()
    return True


@contextlib.contextmanager
def interruptible(what: str):
    """`install(what)`, then run the block; a KeyboardInterrupt (Ctrl-C) or `Terminated`
    (SIGTERM) out of it ends the process through `exit_interrupted`."""
    install(what)
    try:
        yield
    except KeyboardInterrupt as exc:
        exit_interrupted(signal_of(exc), what)


def terminate_at(when: float, line: str) -> threading.Timer:
    """At `when` (seconds since the epoch) write `line` on stderr and send this process
    SIGTERM, as a batch scheduler's time limit would (`install` decides what SIGTERM does: a
    training saves its last completed interval). Returns the started timer; `cancel()` it once
    the work is done."""

    def fire() -> None:
        with contextlib.suppress(OSError):
            os.write(2, f"{line}\n".encode())
        os.kill(os.getpid(), signal.SIGTERM)

    timer = threading.Timer(max(when - time.time(), 0.0), fire)
    timer.daemon = True
    timer.start()
    return timer

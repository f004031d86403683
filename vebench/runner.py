"""The suite runner: plan a scale against a results directory, train what is missing, report.

A run counts as done when its row is in DIR with status 'complete' or 'diverged' (a diverged run
is a result); a 'failed' run is trained again. Resume is running the same command again.

A seed's numbers depend on the seeds vmapped beside it (XLA CPU compiles a different program
for a different number of seeds; measured: seed 1 alone and seed 1 of [0, 1, 2] differ in the
low digits of every loss). So a group is always trained with all its seeds: a partially done
group (a kill between the writes of its runs, or a suite whose seed list grew) is trained in
full, and only its missing runs are copied into DIR, byte for byte (`vebench.group`). Its done
runs are never rewritten. The numbers of every run then equal those of an uninterrupted run.

Any number of runners (and Slurm jobs) can share DIR: each group is claimed by the one process
that trains it, and a runner that finds a group claimed skips it as running elsewhere.

With `stop_at` (`vebench run --stop-after`) a group stops before a log interval that, as long
as its last one, would end after that time, its state saved (`checkpoint.StoppedForTime`); the
runner records nothing of it, goes on to the next group and exits with `STOPPED_EXIT`. A group's
first interval has no length to go by: it starts, and the command's own limit (SIGTERM at the
stop time, `interrupts.terminate_at`) ends it if it runs past.

With `jobs` > 1 the runner trains that many seed groups at once, each in its own worker process
(spawned: a fresh JAX per worker, the same XLA settings, so the same numbers as one at a time).
With `pin_workers`, each is pinned to a slice of the cores of its own (`vebench.placement`:
1.3x the throughput of unpinned workers on 2 cores), and computes the numbers of a process of
that many cores, which XLA compiles for differently. The default is what the machine holds
(`default_jobs`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from concurrent import futures
from pathlib import Path

from vebench import checkpoint, interrupts, placement, results
from vebench.group import CHECKPOINT_EVERY, DONE, Outcome, train_group
from vebench.suite import Scale, SeedGroup, format_seeds


@dataclasses.dataclass(frozen=True)
class GroupPlan:
    """A seed group and, for DIR, which of its seeds are done and which are to train."""

    group: SeedGroup
    done: tuple[int, ...]
    todo: tuple[int, ...]
    failed_before: tuple[int, ...]  # in `todo`: recorded as failed, trained again
    damaged: tuple[int, ...] = ()  # in `todo`: recorded but failing the store's check


# The exit status of a command stopped for its stop time with runs left to train (sysexits.h's
# EX_TEMPFAIL: a temporary failure, to be retried; running the same command again resumes).
STOPPED_EXIT = 75


@dataclasses.dataclass
class Summary:
    complete: int = 0
    diverged: int = 0
    failed: int = 0
    skipped: int = 0  # already done in DIR
    elsewhere: int = 0  # runs of groups another process was training
    stopped: int = 0  # runs of groups stopped for the stop time, their checkpoints kept

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else STOPPED_EXIT if self.stopped else 0

    def line(self) -> str:
        line = (
            f"{self.complete} complete, {self.diverged} diverged, {self.failed} failed, "
            f"{self.skipped} skipped (already in DIR)"
        )
        if self.elsewhere:
            line += f", {self.elsewhere} training in another process (not waited for)"
        if self.stopped:
            line += f", {self.stopped} stopped for --stop-after (run again to resume)"
        return line


def plan(scale: Scale, out: Path, store: results.StoreContents | None = None) -> list[GroupPlan]:
    """Every group of `scale` with its done / to-train seeds in `out`; reads, writes nothing.
    A run whose files fail the store's check (`results.read_store`) is not done. `store`: the
    store's contents when the caller has read them already."""
    store = results.read_store(Path(out)) if store is None else store
    damaged = {d.run_id for d in store.damaged}
    plans = []
    for g in scale.groups:
        ids = dict(zip(g.seeds, g.run_ids(), strict=True))
        status = {s: store.rows.get(rid, {}).get("status") for s, rid in ids.items()}
        plans.append(
            GroupPlan(
                g,
                tuple(s for s in g.seeds if status[s] in DONE),
                tuple(s for s in g.seeds if status[s] not in DONE),
                tuple(s for s in g.seeds if status[s] == "failed"),
                tuple(s for s in g.seeds if ids[s] in damaged),
            )
        )
    return plans


def format_plan(scale: Scale, plans: list[GroupPlan], out: Path) -> str:
    """The plan as text: one line per group, then the totals."""
    width = len(str(len(plans)))
    lines = [
        f"suite {scale.suite}, scale {scale.name}: {len(plans)} seed groups, "
        f"{scale.runs} runs, into {out}"
    ]
    for i, p in enumerate(plans, 1):
        state = "done" if not p.todo else f"train seeds {format_seeds(p.todo)}"
        if p.todo and p.done:
            state += f" (done {format_seeds(p.done)}; the group is trained in full)"
        if p.failed_before:
            state += f" (failed before: {format_seeds(p.failed_before)})"
        if p.damaged:
            state += f" (damaged: {format_seeds(p.damaged)}; retrained)"
        lines.append(
            f"  [{i:>{width}}/{len(plans)}] {p.group.label}, "
            f"seeds {format_seeds(p.group.seeds)}: {state}"
        )
    todo = sum(len(p.todo) for p in plans)
    lines.append(f"{scale.runs - todo} of {scale.runs} runs done, {todo} to train")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s" if m else f"{s}s"


def _interval_line(spec, k: int, row: dict) -> str:
    returns = ", ".join(f"{r:.1f}" for r in row["eval_return"])
    return (
        f"  interval {k + 1}/{spec.evals}: env steps {int(row['env_steps'][0])}, "
        f"eval return [{returns}], {row['time_train_s'][0]:.1f}s"
    )


_PROGRESS = None  # in a worker: the queue its progress lines go to (set by `_start_worker`)


def _start_worker(progress, cores) -> None:
    """Worker initialiser: keep the runner's progress queue; take a slice of the cores from
    `cores` (a queue of `placement.core_slices`, or None: all cores) and pin this worker to it
    before JAX starts; on Linux, have the kernel kill this worker when the runner dies (even by
    SIGKILL): a killed command stops all its work (its claims end with it; the next run resumes
    its groups from their checkpoints)."""
    global _PROGRESS
    _PROGRESS = progress
    if cores is not None:
        placement.pin(cores.get())
    # Ctrl-C (the terminal signals every worker) or the runner's SIGTERM: save the group's
    # last completed interval and end; the runner prints the interrupted line.
    interrupts.install(None, unwind=False)
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: a killed runner's workers end when their current group ends
    if os.getppid() == 1:  # the runner died before the line above ran
        os._exit(1)


def _worker(
    group: SeedGroup, out: str, tags: dict, label: str, cache, every: int, stop_at: float | None
) -> Outcome:
    """In a worker process: train one group into the store; progress lines go to the runner
    (a `checkpoint.StoppedForTime` as well, raised there by the pool)."""
    from vebench.cli import prepare_jax

    prepare_jax(Path(cache) if cache else None)

    def on_interval(k: int, row: dict) -> None:
        _PROGRESS.put(f"  [{label}]{_interval_line(group.spec, k, row)[1:]}")

    return train_group(group, Path(out), tags, on_interval, every, stop_at)


# How long an interrupted runner waits for each worker to save its checkpoint and end (the
# save of the largest cpu-scale group's replay takes seconds).
WORKER_SAVE_S = 60.0

# Resident memory of a worker besides its replay: the interpreter, jax, brax, the networks and
# the compiled programs (measured: 0.8 GB for SAC on InvertedPendulum, 3 seeds).
WORKER_BASE_BYTES = 1_000_000_000
STATE_COPIES = 3  # the state, the program's output and XLA's temporaries
# A stored transition of the largest environment (Walker2d, HalfCheetah: obs and next obs 17,
# q, qd, next q, next qd 9 each, action 6, reward, flags, log-prob: 80 float32), rounded up.
TRANSITION_BYTES = 128 * 4
MAX_JOBS = 1024


def group_memory_bytes(p: GroupPlan) -> int:
    """Estimated peak resident memory of training `p`'s group in a worker: its replays
    (`TRANSITION_BYTES` per transition, per seed) times `STATE_COPIES`, plus a worker's base.
    Computed from the spec alone (building the programs to measure costs seconds per kind)."""
    spec = p.group.spec.resolve()
    transitions = spec.budget().replay_rows * spec.num_envs * len(p.group.seeds)
    return WORKER_BASE_BYTES + STATE_COPIES * transitions * TRANSITION_BYTES


def available_memory_bytes() -> int:
    """MemAvailable of /proc/meminfo (Linux); elsewhere the physical memory."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def default_jobs(plans: list[GroupPlan]) -> int:
    """Seed groups at once: the usable cores, as far as the memory holds the largest group."""
    todo = [p for p in plans if p.todo]
    cores = len(placement.schedulable_cores())
    if not todo:
        return 1
    largest = max(group_memory_bytes(p) for p in todo)
    return max(1, min(cores or 1, len(todo), available_memory_bytes() // largest))


def run_scale(
    scale: Scale,
    out: Path,
    echo: Callable[[str], None],
    store: results.StoreContents | None = None,
    jobs: int = 1,
    pin_workers: bool = False,
    cache_dir: Path | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
    suite_source: str = "",
    stop_at: float | None = None,
) -> Summary:
    """Train every run of `scale` not done in `out`, `jobs` seed groups at once, with progress
    through `echo`. `store`: the store's contents when the caller has read them already (each
    read checks every file). `pin_workers`: each worker on a core slice of its own
    (`vebench.placement`). `cache_dir`: the workers' JAX compilation cache (jobs > 1).
    `checkpoint_every`: intervals between mid-run checkpoints (`vebench.group`). `stop_at`
    (seconds since the epoch): the time by which every group is to have stopped (see the
    module docstring)."""
    out = Path(out)
    store = results.read_store(out) if store is None else store
    plans = plan(scale, out, store)
    summary = Summary(skipped=sum(len(p.done) for p in plans))
    total = sum(len(p.todo) for p in plans)
    todo = [(i, p) for i, p in enumerate(plans, 1) if p.todo]
    # One slice of the cores per pinned worker ([]: unpinned, or fewer cores than jobs).
    pinned = pin_workers and jobs > 1
    slices = placement.core_slices(jobs, placement.schedulable_cores()) if pinned else []
    echo(
        f"suite {scale.suite}, scale {scale.name}: {scale.runs} runs in {len(plans)} seed "
        f"groups; {summary.skipped} done in {out}, {total} to train"
        + (f"; {jobs} groups at once{_placement_line(pin_workers, slices)}" if jobs > 1 else "")
    )
    for damage in store.damaged:
        echo(f"  {damage.line()}: it is trained again if it belongs to this scale")
    t0, finished = time.perf_counter(), 0
    tags = {"suite": scale.suite, "scale": scale.name, "suite_source": suite_source}

    def started(i: int, p: GroupPlan) -> None:
        elapsed = time.perf_counter() - t0
        eta = _duration(elapsed / finished * (total - finished)) if finished else "-"
        echo(
            f"[runs {finished}/{total}] group {i}/{len(plans)}: {p.group.label}, seeds "
            f"{format_seeds(p.todo)} | elapsed {_duration(elapsed)} | ETA {eta}"
        )

    def recorded(i: int, p: GroupPlan, outcome: Outcome) -> None:
        nonlocal finished
        if outcome.state == "running elsewhere":
            echo(f"  group {i}: {_claimed_by(outcome.holder)}; skipped here, it is training there")
            summary.elsewhere += len(p.todo)
            total_left = len(p.todo)
        elif outcome.state == "already done":
            echo(f"  group {i}: recorded by another process meanwhile")
            summary.skipped += len(p.todo)
            total_left = len(p.todo)
        else:
            if outcome.resumed_from:
                echo(f"  group {i}: resumed from its checkpoint ({outcome.resumed_from} intervals)")
            for row in outcome.rows:
                setattr(summary, row["status"], getattr(summary, row["status"]) + 1)
                detail = (
                    row["error"].splitlines()[0]
                    if row["status"] == "failed"
                    else f"final return {row['final_return']:.1f}"
                )
                echo(
                    f"  run {row['run_id']} seed {row['seed']}: {row['status']}, {detail}, "
                    f"wall {row['wall_s']:.0f}s{_resumed_note(row, outcome.resumed_from)}"
                )
            for seed, who in outcome.elsewhere.items():
                echo(f"  seed {seed}: {_claimed_by(who)} in a group of its own; left to it")
            summary.elsewhere += len(outcome.elsewhere)
            total_left = len(outcome.rows) + len(outcome.elsewhere)
        finished += total_left

    def stopped(i: int, p: GroupPlan, stop: checkpoint.StoppedForTime) -> None:
        echo(f"  group {i}: {stop}; nothing of it recorded, run again to resume (--stop-after)")
        summary.stopped += len(p.todo)

    if jobs <= 1:
        for i, p in todo:
            started(i, p)
            spec = p.group.spec
            try:
                outcome = train_group(
                    p.group,
                    out,
                    tags,
                    lambda k, row, s=spec: echo(_interval_line(s, k, row)),
                    checkpoint_every,
                    stop_at,
                )
            except checkpoint.StoppedForTime as stop:
                stopped(i, p, stop)
                continue
            recorded(i, p, outcome)
    else:
        # Runs of a group whose worker died are counted failed (exit status 1), not recorded.
        summary.failed += _run_parallel(
            todo,
            out,
            jobs,
            slices,
            tags,
            cache_dir,
            checkpoint_every,
            stop_at,
            echo,
            started,
            recorded,
            stopped,
        )
    echo(f"[runs {finished}/{total}] finished in {_duration(time.perf_counter() - t0)}")
    return summary


def _placement_line(pin: bool, slices: list[tuple[int, ...]]) -> str:
    """How pinned workers sit on the cores: ', pinned to cores 0 | 1 (one slice each)', or
    ', unpinned (fewer cores than jobs)'; '' for workers not asked to be pinned."""
    if not pin:
        return ""
    if not slices:
        return ", unpinned (fewer cores than jobs)"

    def span(piece: tuple[int, ...]) -> str:
        contiguous = piece == tuple(range(piece[0], piece[-1] + 1))
        return (
            f"{piece[0]}-{piece[-1]}"
            if len(piece) > 1 and contiguous
            else ",".join(map(str, piece))
        )

    return f", pinned to cores {' | '.join(span(p) for p in slices)} (one slice each)"


def _claimed_by(who: dict | None) -> str:
    """'claimed by HOST pid PID (Slurm job J)' for a claim's holder record."""
    who = who or {}
    job = f" (Slurm job {who['slurm_job']})" if who.get("slurm_job") else ""
    return f"claimed by {who.get('host', '?')} pid {who.get('pid', '?')}{job}"


def _resumed_note(row: dict, resumed_from: int) -> str:
    """'' for a run trained in one program; for one resumed after interval `resumed_from`,
    that its wall is this program's and, unless it failed, the seconds it trained over all
    its programs (its phases, `results.PHASE_COLUMNS`: the time after the last checkpoint
    before a stop is lost, so a little short of the walls' sum)."""
    if not resumed_from:
        return ""
    note = f" (this program's, resumed after interval {resumed_from})"
    if row["status"] == "failed":
        return note
    trained = sum(float(row.get(c) or 0.0) for c in results.PHASE_COLUMNS)
    return f"{note}, training {trained:.0f}s over all its programs"


def _run_parallel(
    todo,
    out: Path,
    jobs: int,
    slices,
    tags,
    cache_dir,
    every: int,
    stop_at: float | None,
    echo,
    started,
    recorded,
    stopped,
) -> int:
    """`todo`'s groups in a pool of `jobs` spawned workers (each pinned to one of `slices`
    where given, `placement.core_slices`), each claiming and recording its group in `out`
    (`vebench.group.train_group`), checkpointing every `every` intervals and stopping for
    `stop_at`; `started`, `recorded`, `stopped`: `run_scale`'s reports of a group.
    Returns the number of runs lost to workers that died."""
    context = multiprocessing.get_context("spawn")
    lines = context.Queue()
    stop = threading.Event()

    def forward() -> None:  # workers' progress lines, echoed from this process
        while not stop.is_set():
            try:
                echo(lines.get(timeout=0.2))
            except queue.Empty:
                continue

    printer = threading.Thread(target=forward, daemon=True)
    printer.start()
    # One slice of the cores per worker: a pool starts exactly `jobs` workers and replaces
    # none (a dead worker breaks the pool), so each initialiser takes one slice.
    cores = context.Queue() if slices else None
    for piece in slices:
        cores.put(piece)
    pool = futures.ProcessPoolExecutor(
        jobs, mp_context=context, initializer=_start_worker, initargs=(lines, cores)
    )
    lost: list[int] = []
    try:
        pending = {}
        for i, p in todo:
            cache = str(cache_dir) if cache_dir else None
            fut = pool.submit(_worker, p.group, str(out), tags, f"group {i}", cache, every, stop_at)
            pending[fut] = (i, p)
        queued = list(pending.items())
        for _fut, (i, p) in queued[:jobs]:
            started(i, p)
        announced = jobs
        for fut in futures.as_completed(pending):
            i, p = pending[fut]
            try:
                outcome = fut.result()
            except checkpoint.StoppedForTime as stop:
                stopped(i, p, stop)
                outcome = None
            except futures.process.BrokenProcessPool:
                echo(
                    f"  group {i}: its worker died (killed, or out of memory: try fewer --jobs);"
                    " nothing of it was recorded; run the same command again to train it"
                )
                lost.append(len(p.todo))
                continue
            if outcome is not None:
                recorded(i, p, outcome)
            if announced < len(queued):
                started(*queued[announced][1])
                announced += 1
    except BaseException:
        # Interrupted: end the workers now (Python 3.11's pool has no public way to; its
        # shutdown forgets them, so they are taken first), each saving its group's last
        # completed interval as it goes (this process's end waits for them), then let the
        # pool see them gone.
        procs = list((getattr(pool, "_processes", None) or {}).values())
        with interrupts.exit_held():
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.join(WORKER_SAVE_S)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        stop.set()
        printer.join()
        with contextlib.suppress(queue.Empty, OSError, ValueError):
            while True:  # lines that arrived after the printer's last look
                echo(lines.get_nowait())
    return sum(lost)

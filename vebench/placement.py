"""Where a training process runs on a CPU host: which cores it may use, and XLA's threads there.

XLA's CPU runtime runs a program on the calling thread and, by default, splits its larger
operations over an Eigen thread pool of one thread per schedulable core. Two training processes
on two cores (`vebench run --jobs 2`) then keep about six threads busy on two cores, and each
trains slower than its share. Measured with `vebench time` on an AMD EPYC (family 25, model 1),
2 cores, Cartpole SwingUp SAC-AE oracle H = 30, one seed, per training iteration:

| processes at once | placement | ms per iteration, each |
|---|---|---|
| 1 | all cores, Eigen's pool (XLA's default) | 52.6 |
| 1 | all cores, Eigen on the calling thread | 46.4 |
| 1 | one core (`taskset -c 0`), Eigen's pool | 71.4 |
| 1 | one core, Eigen on the calling thread | 64.9 |
| 2 | unpinned, Eigen's pool | 84.0-90.5 |
| 2 | unpinned, Eigen on the calling thread | 83.8-84.5 |
| 2 | one core each (pinned), Eigen on the calling thread | 65.2-65.7 |

So `vebench run --jobs N --pin-workers` gives each worker a slice of the cores of its own
(`core_slices`, `pin`), and a process with one core (a pinned worker, `taskset`, a Slurm job of
one CPU) runs Eigen on its calling thread (`use_one_thread_on_one_core`, which every training
process calls as it starts): 1.3x the throughput of two unpinned workers, 1.6x that of one
process at a time (52.6 ms against 65.5 / 2).

Pinning is asked for, not the default, because XLA compiles for the cores a process may use:
measured (same host, Cartpole SwingUp SAC-AE oracle H = 5, 600 steps), a process on one core
computes other numbers than one on two cores from the first interval on (losses and gradient
statistics apart in the 4th to 6th digit there; final returns 0.3083 and 0.3092), with or
without the Eigen flag; the flag itself changes no number (two cores: bit for bit; one core:
bit for bit; so also a CE-learned run of 3,000 steps on two cores). A pinned worker's runs are
thus those of a process of its cores, not those of `--jobs 1` on the whole machine.

Every run records what it had (`record`: `process_cores`, `xla_flags` in its row), so a wall time
says how it was run and a run can be trained again as it was (`taskset -c` to as many cores).
"""

from __future__ import annotations

import os

# XLA's flag that runs Eigen's operations on the calling thread (no intra-op pool).
EIGEN_FLAG_NAME = "--xla_cpu_multi_thread_eigen"
ONE_THREAD_FLAG = f"{EIGEN_FLAG_NAME}=false"


def schedulable_cores() -> tuple[int, ...]:
    """The cores this process may run on (its affinity; elsewhere 0 .. cpu_count - 1)."""
    if hasattr(os, "sched_getaffinity"):
        return tuple(sorted(os.sched_getaffinity(0)))
    return tuple(range(os.cpu_count() or 1))


def core_slices(jobs: int, cores: tuple[int, ...]) -> list[tuple[int, ...]]:
    """`cores` split into `jobs` disjoint slices of consecutive cores, sizes differing by at
    most one (7 cores, 3 jobs: 3, 2, 2), one per worker; [] when there are fewer cores than
    jobs (the workers then share all cores, as the OS schedules them)."""
    if jobs < 1 or len(cores) < jobs:
        return []
    size, extra = divmod(len(cores), jobs)
    slices, start = [], 0
    for i in range(jobs):
        end = start + size + (1 if i < extra else 0)
        slices.append(tuple(cores[start:end]))
        start = end
    return slices


def use_one_thread_on_one_core(environ: os._Environ | dict = os.environ) -> bool:
    """Before JAX starts its backend: where this process may run on one core only, run XLA's
    Eigen operations on the calling thread (`ONE_THREAD_FLAG` added to XLA_FLAGS), unless
    XLA_FLAGS already sets that flag. Returns whether the flag was added. After the backend has
    started, XLA has read its flags: nothing changes (False)."""
    from jax._src import xla_bridge

    flags = environ.get("XLA_FLAGS", "")
    if len(schedulable_cores()) != 1 or EIGEN_FLAG_NAME in flags:
        return False
    if xla_bridge.backends_are_initialized():
        return False
    environ["XLA_FLAGS"] = f"{flags} {ONE_THREAD_FLAG}".strip()
    return True


def pin(cores: tuple[int, ...]) -> None:
    """Confine this process to `cores` (Linux; elsewhere nothing), before JAX's first use."""
    if cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, cores)


def record() -> dict:
    """The placement fields of a run row: the cores the process could run on and the XLA
    flags it ran with."""
    return {
        "process_cores": len(schedulable_cores()),
        "xla_flags": os.environ.get("XLA_FLAGS") or "none",
    }

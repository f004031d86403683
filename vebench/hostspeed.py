"""What the host is and how fast it computes, for the record of every run and timing.

A wall time is a fact about the host that made it. The hosts of the committed store differ by
3-5x on the same training program (two 2-core x86_64 machines at the same load of about 2: a
log interval of Cartpole SwingUp Retrace H = 10 took 120-241 s on one and 595-657 s on an AMD
EPYC of family 23, model 1), and the load average (`vebench.train.host_load`) cannot tell a
slow host from a busy one. So each run
records the CPU's model (`cpu_model`, in the run row as `host_cpu`) and, after every log
interval, the speed of a fixed kernel on it (`matmul_gflops`, metric `host_gflops`): walls of
runs whose hosts differ in it are not the methods' differences.
"""

from __future__ import annotations

import functools
import platform
import time
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")
# The kernel: CHAIN float32 products of N x N matrices in one jitted program, about 0.27 GFLOP;
# tens of milliseconds on a 2-core CPU, small beside a log interval of seconds to hours.
N = 256
CHAIN = 8
REPEATS = 3


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's name, e.g. 'AMD EPYC (family 23, model 1)': the first processor's 'model name'
    in /proc/cpuinfo (or `cpuinfo`, its text), with its family and model where given, since a
    vendor's name can cover generations of different speed. Elsewhere `platform.processor()`,
    else the machine type ('x86_64', what runs recorded before this field had the model)."""
    if cpuinfo is None:
        try:
            cpuinfo = CPUINFO.read_text(errors="replace")
        except OSError:
            cpuinfo = ""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            break  # the first processor's block ends at its blank line
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    name = fields.get("model name") or platform.processor() or platform.machine()
    if "cpu family" in fields and "model" in fields:
        return f"{name} (family {fields['cpu family']}, model {fields['model']})"
    return name


def gflops(n: int, chain: int, seconds: float) -> float:
    """GFLOP/s of `chain` products of n x n matrices (2 n^3 operations each) in `seconds`."""
    return 2.0 * n**3 * chain / seconds / 1e9


@functools.cache
def _kernel():
    """The compiled kernel and its input (compiled once per process)."""
    import jax
    import jax.numpy as jnp

    def chain(a):
        def step(_, x):
            return jnp.tanh(x @ a)  # tanh keeps the values bounded over the chain

        return jax.lax.fori_loop(0, CHAIN, step, a)

    a = jax.random.normal(jax.random.PRNGKey(0), (N, N), jnp.float32) / N**0.5
    program = jax.jit(chain).lower(a).compile()
    jax.block_until_ready(program(a))
    return program, a


def matmul_gflops() -> float:
    """The host's speed now: GFLOP/s of the kernel, the best of `REPEATS` calls (the best, so
    that it measures the host rather than a moment's contention, which `host_load` records)."""
    import jax

    program, a = _kernel()
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        jax.block_until_ready(program(a))
        best = min(best, time.perf_counter() - t0)
    return gflops(N, CHAIN, best)

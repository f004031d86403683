"""The tiny point-mass suite the runner, store and Slurm tests share: two seed groups of two
seeds (SAC H=0 and Retrace H=2), seconds per group; how to run it, in the foreground or beside
a test; how to read a store's status; how to compare two stores."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from vebench import results
from vebench.train import is_host_measurement

VEBENCH = Path(sys.executable).parent / "vebench"

# The environment of a subprocess that compiles with XLA's full optimizations (conftest.py turns
# most of them off for the tests).
OPTIMIZED_ENV = {"JAX_DISABLE_MOST_OPTIMIZATIONS": "0"}

# The metrics every run records at every log interval (vebench.train), whatever its method.
INTERVAL_METRICS = frozenset(
    {
        "eval_return",
        "critic_loss",
        "actor_loss",
        "alpha",
        "entropy",
        "critic_grad_mean",
        "critic_grad_std",
        "actor_grad_mean",
        "actor_grad_std",
        "model_error",
        "diverged",
        "time_train_s",
        "time_eval_s",
        "host_load",
        "host_gflops",
    }
)

TINY_SUITE = """
description = "point mass, two seed groups of two seeds"
seeds = 2
[fixed]
env = "point_mass"
steps = 600
min_replay = 256
batch_size = 32
evals = 2
eval_episodes = 4
hidden = [32, 32]
profile_phases = false
[grid]
horizon = [0, 2]
[[methods]]
expansion = "retrace"
[scales.smoke]
"""


def vebench_run(suite: Path, out: Path, cache: Path, *extra: str) -> list[str]:
    """`vebench run` of `suite`, one group at a time unless `extra` says otherwise (another
    --jobs, or --executor slurm)."""
    extra = extra if "--jobs" in extra or "--executor" in extra else ("--jobs", "1", *extra)
    return [
        str(VEBENCH),
        "run",
        str(suite),
        "--scale",
        "smoke",
        "--out",
        str(out),
        "--cache-dir",
        str(cache),
        *extra,
    ]


class BackgroundRun:
    """A `vebench run` (`command`, writing `store` and compiling into `cache`) started at once in
    a subprocess, to train while a test does something else; `result()` waits for it, asserts
    it succeeded, prints its wall time and returns `store`; `stop()` kills it if it still runs."""

    def __init__(
        self, command: list[str], store: Path, cache: Path, timeout_s: float, env=None, suite=None
    ):
        self.store, self.cache, self.suite, self.timeout_s = store, cache, suite, timeout_s
        self._started = time.monotonic()
        self._proc = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=None if env is None else {**os.environ, **env},
        )
        self._stderr = ""

    def result(self) -> Path:
        if self._proc.returncode is None:
            _, self._stderr = self._proc.communicate(timeout=self.timeout_s)
            print(f"\n{self.store.name}: {time.monotonic() - self._started:.0f}s wall")
        assert self._proc.returncode == 0, self._stderr[-3000:]
        return self.store

    def stop(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()


def status(out: Path) -> str:
    """What `vebench status` prints of the store `out` (asserting it exits 0)."""
    done = subprocess.run(
        [str(VEBENCH), "status", str(out)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def assert_same_results(a: Path, b: Path) -> None:
    """Same run ids, statuses and final returns; equal metric values (the host's measurements,
    `vebench.train.HOST_MEASUREMENTS`, aside); no row
    twice; the consolidated tables agree with the per-run files."""
    ra, rb = (results.load_runs(d).sort_values("run_id").reset_index(drop=True) for d in (a, b))
    assert ra.run_id.is_unique and list(ra.run_id) == list(rb.run_id)
    cols = ["run_id", "seed", "method", "horizon", "status", "final_return", "env_steps"]
    pd.testing.assert_frame_equal(ra[cols], rb[cols], check_exact=True)
    key = ["run_id", "metric", "env_step"]
    ma, mb = (results.load_metrics(d) for d in (a, b))
    ma, mb = (
        m[~m.metric.map(is_host_measurement)].sort_values(key).reset_index(drop=True)
        for m in (ma, mb)
    )
    assert not ma.duplicated(key).any() and len(ma) > 0
    pd.testing.assert_frame_equal(ma, mb, check_exact=True)
    for d in (a, b):
        assert sorted(results.read_table(d / "runs.csv").run_id) == sorted(ra.run_id)
        assert len(results.read_table(d / "metrics.csv")) == len(results.load_metrics(d))

"""What test modules share: the test run's compilation cache; the tiny suite and one
uninterrupted reference run of it (compiled once per session; the runner, store and Slurm tests
compare their stores with it); one real single-node Slurm cluster per test process; the order
in which `make test`'s processes take the test files."""

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

# Every `vebench` command the tests run without `--cache-dir` (in this process, or in a
# subprocess, which inherits the environment) compiles into one cache of this test run instead
# of the user's ~/.cache/vebench/jax. Set before any test module imports vebench.cli, which
# reads it once. The first process to load this file (pytest-xdist's controller under
# `make test`) makes the directory, its workers inherit it, and the maker removes it at exit.
_RUN_CACHE_VAR = "VEBENCH_TEST_RUN_JAX_CACHE"
_MADE_RUN_CACHE = _RUN_CACHE_VAR not in os.environ
if _MADE_RUN_CACHE:
    os.environ[_RUN_CACHE_VAR] = tempfile.mkdtemp(prefix="vebench-test-jax-")
os.environ["VEBENCH_JAX_CACHE"] = os.environ[_RUN_CACHE_VAR]

# The tests' programs are small and run for seconds; compiling them is most of their time. So
# they compile with most of XLA's optimizations off (JAX_DISABLE_MOST_OPTIMIZATIONS, read by JAX
# at import and inherited by every subprocess and Slurm job of the run): on a 2-core AMD EPYC
# (family 23, model 1) a point-mass critic expansion on the learned model compiled in 42 s
# instead of 110 s and trained as fast. Numbers differ from an optimized build's in float
# rounding only, and every comparison of two runs compares runs of one test run. The learning
# check compiles optimized, as users' runs do (`optimized_compilation`): its InvertedPendulum
# SAC trained 1.65 times slower unoptimized; so do the long Slurm tests' runs. Set here, before
# anything imports JAX; `JAX_DISABLE_MOST_OPTIMIZATIONS=0 make test` runs every test optimized.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

from slurm_cluster import SlurmCluster, unavailable_reason  # noqa: E402
from tiny_suite import OPTIMIZED_ENV, TINY_SUITE, vebench_run  # noqa: E402

# The files of minutes, longest first (seconds on 2 quiet cores, one process, 2026-12-18:
# environments 371, the learning check 199, training 198, runner 111, paper environments 102).
# pytest-xdist hands whole files to its processes in collection order, so these go first and
# the two processes end together instead of one finishing a long file alone.
LONGEST_FIRST = [
    "test_envs.py",
    "test_learning.py",
    "test_train.py",
    "test_runner.py",
    "test_paper_envs.py",
]


def pytest_unconfigure(config):
    if _MADE_RUN_CACHE:
        shutil.rmtree(os.environ[_RUN_CACHE_VAR], ignore_errors=True)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(rank)))


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "tiny.toml"
    path.write_text(TINY_SUITE)
    return path


@pytest.fixture(scope="session")
def reference(tiny, tmp_path_factory):
    """(store, compilation cache) of one uninterrupted `--jobs 1` run of the tiny suite."""
    root = tmp_path_factory.mktemp("reference")
    ref, cache = root / "ref", root / "cache"
    done = subprocess.run(
        vebench_run(tiny, ref, cache), capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "summary: 4 complete, 0 diverged, 0 failed, 0 skipped" in done.stdout
    assert "[runs 2/4] group 2/2: sac-retrace H=2" in done.stderr and "ETA" in done.stderr
    return ref, cache


@pytest.fixture(scope="session")
def slurm(tmp_path_factory):
    """A running cluster, started once per test process (the Slurm and smoke-suite tests share
    it); SLURM_CONF set for the test process and its children (submitit calls sbatch, squeue and
    sacct with this process's environment). Skips, saying why, where none can start."""
    reason = unavailable_reason()
    if reason is not None:
        pytest.skip(f"no Slurm cluster here: {reason}")
    with SlurmCluster(tmp_path_factory.mktemp("slurm")) as cluster:
        print(f"\nslurm: cluster started in {cluster.start_seconds:.1f}s")
        with pytest.MonkeyPatch.context() as patch:
            patch.setenv("SLURM_CONF", cluster.env["SLURM_CONF"])
            yield cluster


@pytest.fixture
def optimized_compilation(monkeypatch):
    """XLA's full optimizations for the programs this test compiles, in this process and in
    the subprocesses and Slurm jobs it starts (see above)."""
    import jax

    for name, value in OPTIMIZED_ENV.items():
        monkeypatch.setenv(name, value)
    before = jax.config.values["jax_disable_most_optimizations"]
    jax.config.update("jax_disable_most_optimizations", False)
    yield
    jax.config.update("jax_disable_most_optimizations", before)

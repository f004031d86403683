"""Placement of training processes on CPU cores (vebench.placement): the core slices of the
runner's workers and XLA's one-thread flag for a process with one core."""

import json
import os
import subprocess
import sys

import pytest
from jax._src import xla_bridge

from vebench import placement


@pytest.mark.parametrize(
    "jobs, cores, slices",
    [
        (2, (0, 1), [(0,), (1,)]),
        (1, (0, 1), [(0, 1)]),
        (3, tuple(range(7)), [(0, 1, 2), (3, 4), (5, 6)]),
        (2, (0, 2, 4, 6), [(0, 2), (4, 6)]),  # an affinity with gaps: its cores, in order
        (4, tuple(range(16)), [(0, 1, 2, 3), (4, 5, 6, 7), (8, 9, 10, 11), (12, 13, 14, 15)]),
        (3, (0, 1), []),  # fewer cores than jobs: no slices, the workers share the cores
        (0, (0, 1), []),
    ],
)
def test_core_slices_split_the_cores_into_disjoint_near_equal_slices(jobs, cores, slices):
    assert placement.core_slices(jobs, cores) == slices


@pytest.fixture
def backend_not_started(monkeypatch):
    """This test process has started JAX's backend; the flag logic is for one that has not."""
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: False)


def one_core(monkeypatch, cores=(3,)):
    monkeypatch.setattr(placement, "schedulable_cores", lambda: cores)


def test_one_core_adds_the_one_thread_flag_to_xla_flags(monkeypatch, backend_not_started):
    one_core(monkeypatch)
    environ = {}
    assert placement.use_one_thread_on_one_core(environ)
    assert environ == {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"}
    environ = {"XLA_FLAGS": "--xla_dump_to=/tmp/d"}
    assert placement.use_one_thread_on_one_core(environ)
    assert environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/d --xla_cpu_multi_thread_eigen=false"
    # Called again (a worker's initialiser, then its training): the flag is there once.
    assert not placement.use_one_thread_on_one_core(environ)
    assert environ["XLA_FLAGS"].count("multi_thread_eigen") == 1


@pytest.mark.parametrize(
    "case, cores, flags",
    [
        ("several cores keep XLA's pool", (0, 1), ""),
        ("the user's own setting wins", (0,), "--xla_cpu_multi_thread_eigen=true"),
    ],
)
def test_xla_flags_unchanged(monkeypatch, backend_not_started, case, cores, flags):
    one_core(monkeypatch, cores)
    environ = {"XLA_FLAGS": flags} if flags else {}
    before = dict(environ)
    assert not placement.use_one_thread_on_one_core(environ), case
    assert environ == before, case


def test_a_started_backend_is_left_alone(monkeypatch):
    """XLA has read its flags once the backend runs: adding one then would be a lie."""
    one_core(monkeypatch)
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: True)
    environ = {}
    assert not placement.use_one_thread_on_one_core(environ)
    assert environ == {}


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs Linux's affinity")
def test_a_process_on_one_core_trains_with_the_flag_and_records_it():
    """A fresh process confined to one core (as `taskset -c` or a one-CPU Slurm job leaves it):
    `prepare_jax` adds the flag before JAX starts, XLA accepts it (a computation runs), and
    the run row's placement fields say so."""
    core = min(os.sched_getaffinity(0))
    code = (
        "import json, os, jax.numpy as jnp\n"
        f"os.sched_setaffinity(0, {{{core}}})\n"
        "from vebench.cli import prepare_jax\n"
        "from vebench import placement\n"
        "prepare_jax(None)\n"
        "assert float(jnp.ones(3).sum()) == 3.0\n"
        "print(json.dumps(placement.record()))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    record = json.loads(done.stdout.strip().splitlines()[-1])
    assert record == {"process_cores": 1, "xla_flags": "--xla_cpu_multi_thread_eigen=false"}


def test_record_names_no_flags_as_none(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert placement.record()["xla_flags"] == "none"
    assert placement.record()["process_cores"] == len(placement.schedulable_cores())

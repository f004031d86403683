"""Fixtures shared by test modules: the tiny suite and one uninterrupted reference run of it
(compiled once per session; the runner, store and Slurm tests compare their stores with it)."""

import subprocess

import pytest
from tiny_suite import TINY_SUITE, vebench_run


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

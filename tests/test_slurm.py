"""`vebench run --executor slurm` against a real single-node Slurm cluster (started here by
`slurm_cluster.SlurmCluster`; skipped with one line where it cannot start: no root, no package
registry). The quick test runs in `make test`; the ones marked `long` (minutes: a scancel and
a real time limit) run in `make test-long`, which `.ci/run` calls; the smoke suite through Slurm
is in test_smoke_suite.py.

Every test compares the store the Slurm jobs wrote with a local run's, bit for bit (wall times
aside), and reads `vebench status` during and after."""

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tiny_suite import (
    OPTIMIZED_ENV,
    BackgroundRun,
    assert_same_results,
    status,
    vebench_run,
)
from typer.testing import CliRunner

from vebench import results
from vebench.cli import app

# One seed group of two seeds, 30 log intervals: about 1.5-3 minutes of training on the 2 cores
# of 2026-12-18's host and about 7 on the AMD EPYC of 2026-12-22's, so a 2-minute time limit
# interrupts it on either and a scancel after its 5th interval finds it running.
LONG_SUITE = """
description = "point mass, one group of two seeds, 30 intervals of 14000 steps"
seeds = 2
[fixed]
env = "point_mass"
steps = 420256
min_replay = 256
batch_size = 32
evals = 30
eval_episodes = 4
hidden = [32, 32]
profile_phases = false
[grid]
horizon = [2]
[[methods]]
expansion = "retrace"
[scales.smoke]
"""


# LONG_SUITE's runs train for minutes from a few compiled programs, so they and the Slurm jobs
# compared with them compile with XLA's full optimizations (OPTIMIZED_ENV, `optimized_compilation`):
# unoptimized, an interval took 30-36 s beside the reference run on a 2-core AMD EPYC, against
# 14-15 s optimized.


def slurm_run(suite: Path, out: Path, cache: Path, *extra: str) -> list[str]:
    return vebench_run(suite, out, cache, "--executor", "slurm", *extra)


def sacct(job: str, *extra: str) -> list[str]:
    done = subprocess.run(
        ["sacct", "-n", "-P", "-X", "-o", "JobID,State", "-j", job, *extra],
        capture_output=True,
        text=True,
        timeout=60,
    )
    return done.stdout.split()


def job_records(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in (out / ".work").glob("*/slurm.json")]


def saved_intervals(out: Path) -> list[int]:
    """The interval counts the jobs' pre-emption handlers logged saving (`vebench.slurm`)."""
    logs = "".join(p.read_text() for p in (out / ".slurm").glob("*/*_log.out"))
    return [int(n) for n in re.findall(r"signal: saved a checkpoint after (\d+) intervals", logs)]


def wait_for(condition, what: str, timeout_s: float = 600, poll_s: float = 0.5):
    deadline = time.monotonic() + timeout_s
    while not (value := condition()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(poll_s)
    return value


def test_slurm_jobs_write_the_runs_of_a_local_run_and_a_rerun_submits_nothing(
    slurm, tiny, reference, tmp_path
):
    (ref, cache), out = reference, tmp_path / "out"
    done = subprocess.run(
        slurm_run(tiny, out, cache, "--wait"), capture_output=True, text=True, timeout=900
    )
    print(done.stderr + done.stdout)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "2 submitted (job array" in done.stderr
    assert "summary: 4 of 4 runs done, 0 not; jobs: 2 completed" in done.stdout
    assert_same_results(out, ref)
    runs = results.load_runs(out)
    assert set(runs.suite) == {"tiny"} and set(runs.scale) == {"smoke"}
    shown = status(out)
    print(shown)
    assert "suite tiny, scale smoke: 4 runs: 4 complete, 0 diverged, 0 running, 0 queued, " in shown
    assert "0 failed, 0 missing" in shown
    again = subprocess.run(slurm_run(tiny, out, cache), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "2 done" in again.stderr and "0 submitted" in again.stderr


@pytest.fixture(scope="module")
def long_reference(tmp_path_factory):
    """An uninterrupted local run of LONG_SUITE (`.suite`, `.cache`), started when first asked
    for and awaited when `.result()` is called (it trains while the Slurm jobs do)."""
    root = tmp_path_factory.mktemp("long")
    suite, ref, cache = root / "long.toml", root / "ref", root / "cache"
    suite.write_text(LONG_SUITE)
    run = BackgroundRun(vebench_run(suite, ref, cache), ref, cache, 1200, OPTIMIZED_ENV, suite)
    yield run
    run.stop()


@pytest.mark.long
def test_scancel_mid_run_then_the_same_command_completes_without_duplicates(
    slurm, long_reference, optimized_compilation, tmp_path
):
    suite, cache, out = long_reference.suite, long_reference.cache, tmp_path / "out"
    sub = subprocess.run(
        slurm_run(suite, out, cache, "--checkpoint-every", "5"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert sub.returncode == 0, sub.stderr[-3000:]
    (job,) = [r["job_id"] for r in job_records(out)]
    wait_for(lambda: list((out / ".work").glob("*/checkpoint/5/_CHECKPOINT_METADATA")), "ckpt 5")
    during = status(out)
    print(during)
    assert "2 running" in during and f"Slurm job {job} RUNNING" in during
    # The same command while the job trains submits nothing.
    twice = subprocess.run(
        slurm_run(suite, out, cache), capture_output=True, text=True, timeout=300
    )
    assert twice.returncode == 0 and "1 training elsewhere" in twice.stderr, twice.stderr
    assert "0 submitted" in twice.stderr and len(job_records(out)) == 1
    subprocess.run(["scancel", job], check=True, timeout=60)
    wait_for(lambda: "CANCELLED" in sacct(job)[0], f"job {job} cancelled", 120)

    # sacct says CANCELLED while the job's process may still be dying (the step is COMPLETING
    # and its claim held, so the group still reads as running); Slurm kills it within KillWait.
    def failed_status() -> str:
        shown = status(out)
        return shown if "2 failed" in shown else ""

    cancelled = wait_for(failed_status, "the cancelled job's claim to be freed", 180)
    print(cancelled)
    assert "2 failed" in cancelled and f"Slurm job {job} CANCELLED; log " in cancelled
    assert not list((out / "runs").glob("*.json"))
    again = subprocess.run(
        slurm_run(suite, out, cache, "--checkpoint-every", "5", "--wait"),
        capture_output=True,
        text=True,
        timeout=1200,
    )
    print(again.stderr + again.stdout)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "1 submitted" in again.stderr
    runs = results.load_runs(out)
    assert (runs.resumed_from_interval >= 5).all()
    assert_same_results(out, long_reference.result())
    after = status(out)
    assert "2 runs: 2 complete, 0 diverged, 0 running, 0 queued, 0 failed, 0 missing" in after


@pytest.mark.long
def test_a_job_at_its_time_limit_checkpoints_is_requeued_and_resumes(
    slurm, long_reference, optimized_compilation, tmp_path
):
    """--time-limit 2 --signal-delay 30: Slurm sends SIGUSR2 60-90 s into the job, which saves
    its state at once (no periodic checkpoints: --checkpoint-every 0) and is requeued; once an
    attempt has saved at least one interval, the test raises the job's time limit (`scontrol
    update`), so the requeued job resumes from it and finishes in one more attempt however slow
    the host (on a host 3-5 times slower than 2026-12-18's, the 2-minute limit requeued it 13
    times, and a loaded one saved 0 intervals in its first minute); the runs equal the
    uninterrupted local run's."""
    suite, cache, out = long_reference.suite, long_reference.cache, tmp_path / "out"
    cmd = slurm_run(
        suite, out, cache, "--time-limit", "2", "--signal-delay", "30", "--checkpoint-every", "0"
    )
    proc = subprocess.Popen(
        [*cmd, "--wait"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    seen, job, raised = set(), None, False
    while proc.poll() is None:
        shown = status(out) if (out / ".work").exists() else ""
        seen |= {s for s in ("running", "queued") if f"  {s}: " in shown}
        if job is None and (records := job_records(out)):
            (job,) = [r["job_id"] for r in records]
        if job is not None and not raised and any(n >= 1 for n in saved_intervals(out)):
            subprocess.run(
                ["scontrol", "update", f"JobId={job}", "TimeLimit=30"], check=True, timeout=60
            )
            raised = True
        time.sleep(2)
    stdout, stderr = proc.communicate()
    print(stderr + stdout)
    assert proc.returncode == 0, stderr[-3000:]
    assert job == stderr.split("(job array ")[1].split(")")[0]  # one job: no array task id
    assert "running" in seen and raised
    # Every attempt of the job (sacct records the last ones a few seconds after squeue).
    requeued = wait_for(lambda: [h for h in sacct(job, "-D") if "REQUEUED" in h], "sacct", 120)
    print(f"job {job}: requeued {len(requeued)} times")
    print(f"intervals saved at each signal: {saved_intervals(out)}")
    runs = results.load_runs(out)
    assert (runs.resumed_from_interval > 0).all()
    assert_same_results(out, long_reference.result())
    assert "2 complete" in status(out)


def test_the_slurm_executor_refuses_bad_options_and_a_missing_submitit(tmp_path, monkeypatch):
    def invoke(*extra):
        return CliRunner().invoke(
            app, ["run", "smoke", "--scale", "smoke", "--out", str(tmp_path / "o"), *extra]
        )

    for extra, message in (
        (("--executor", "pbs"), "bad --executor 'pbs'; allowed: local, slurm"),
        (("--partition", "gpu"), "--partition needs --executor slurm"),
        (("--executor", "slurm", "--time-limit", "0"), "bad --time-limit 0; allowed"),
        (("--executor", "slurm", "--jobs", "2"), "--jobs is for --executor local"),
        (("--executor", "slurm", "--pin-workers"), "--pin-workers is for --executor local"),
        (("--checkpoint-every", "-1"), "bad --checkpoint-every -1"),
    ):
        result = invoke(*extra)
        assert result.exit_code == 2 and message in result.output, (extra, result.output)
    monkeypatch.setitem(sys.modules, "submitit", None)  # as if it were not installed
    result = invoke("--executor", "slurm")
    assert result.exit_code == 2
    assert "needs submitit, which is not installed" in result.output
    assert "pip install 'vebench[slurm]'" in result.output
    assert not (tmp_path / "o").exists()

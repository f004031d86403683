"""The suite runner on a tiny point-mass suite: --dry-run writes nothing; a run killed with
SIGKILL and run again ends with exactly the results of an uninterrupted run; a partially done
group is completed with the numbers of an uninterrupted run; resume trains nothing when all is
done; a run that raises is recorded as failed, sets the exit status and is retried on resume.
(The smoke suite end to end is in test_smoke_suite.py, `make test-long`.)"""

import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
from tiny_suite import assert_same_results, vebench_run
from typer.testing import CliRunner

from vebench import checkpoint, locks, placement, results, runner, status
from vebench import suite as suites
from vebench.cli import app
from vebench.group import group_key


def test_dry_run_prints_the_plan_and_writes_nothing(tiny, tmp_path):
    out, cache = tmp_path / "out", tmp_path / "cache"
    result = CliRunner().invoke(app, vebench_run(tiny, out, cache, "--dry-run")[1:])
    assert result.exit_code == 0, result.output
    assert "[1/2] sac H=0 P=1 on point_mass, seeds 0,1: train seeds 0,1" in result.output
    assert "[2/2] sac-retrace H=2 P=1 on point_mass, seeds 0,1: train seeds 0,1" in result.output
    assert "0 of 4 runs done, 4 to train" in result.output
    assert not out.exists() and not cache.exists()


def test_seeds_replace_the_scales_and_those_done_stay_done(tiny, reference, tmp_path):
    ref, cache = reference  # seeds 0 and 1 of both groups recorded
    before = sorted(p.name for p in (ref / "runs").iterdir())
    result = CliRunner().invoke(
        app, vebench_run(tiny, ref, cache, "--dry-run", "--seeds", "0-3")[1:]
    )
    assert result.exit_code == 0, result.output
    assert "[1/2] sac H=0 P=1 on point_mass, seeds 0-3: train seeds 2,3" in result.output
    assert "4 of 8 runs done, 4 to train" in result.output
    assert sorted(p.name for p in (ref / "runs").iterdir()) == before
    bad = CliRunner().invoke(app, vebench_run(tiny, ref, cache, "--dry-run", "--seeds", "3-1")[1:])
    assert bad.exit_code == 2
    assert "--seeds: bad seeds '3-1': range '3-1' is reversed" in bad.output


def test_seeds_apart_plans_each_seed_as_a_group_and_those_done_stay_done(tiny, reference):
    ref, cache = reference  # seeds 0 and 1 of both groups recorded, each group one program
    result = CliRunner().invoke(
        app, vebench_run(tiny, ref, cache, "--dry-run", "--seeds", "0-2", "--seeds-apart")[1:]
    )
    assert result.exit_code == 0, result.output
    assert "[1/6] sac H=0 P=1 on point_mass, seeds 0: done" in result.output
    assert "[3/6] sac H=0 P=1 on point_mass, seeds 2: train seeds 2" in result.output
    assert "[6/6] sac-retrace H=2 P=1 on point_mass, seeds 2: train seeds 2" in result.output
    assert "4 of 6 runs done, 2 to train" in result.output


def test_kill_resume_and_partial_groups_equal_an_uninterrupted_run(tiny, reference, tmp_path):
    (ref, cache), out = reference, tmp_path / "out"

    # Kill -9 as soon as the first run is recorded, then run the same command again.
    proc = subprocess.Popen(
        vebench_run(tiny, out, cache), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 600
    while not list((out / "runs").glob("*.json")) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_with = results.completed_run_ids(out)
    assert 1 <= len(killed_with) < 4
    again = subprocess.run(
        vebench_run(tiny, out, cache), capture_output=True, text=True, timeout=900
    )
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"{len(killed_with)} skipped" in again.stdout
    assert_same_results(out, ref)

    # Everything done: a dry run says so, and a run trains nothing and rewrites no run.
    before = {p.name: p.read_bytes() for p in (out / "runs").glob("*.json")}
    plan = subprocess.run(
        vebench_run(tiny, out, cache, "--dry-run"), capture_output=True, text=True, timeout=300
    )
    assert plan.returncode == 0 and "4 of 4 runs done, 0 to train" in plan.stdout
    idle = subprocess.run(
        vebench_run(tiny, out, cache), capture_output=True, text=True, timeout=300
    )
    assert idle.returncode == 0 and "0 complete, 0 diverged, 0 failed, 4 skipped" in idle.stdout
    assert "] group " not in idle.stderr
    assert {p.name: p.read_bytes() for p in (out / "runs").glob("*.json")} == before

    # A partially done group (one of its two runs missing) is trained in full, and only the
    # missing run is recorded: equal to the uninterrupted run, the other run left untouched.
    part = tmp_path / "part"
    shutil.copytree(ref, part)
    group = suites.load(str(tiny)).scale("smoke").groups[1]
    gone, kept = group.run_ids()[1], group.run_ids()[0]
    (part / "runs" / f"{gone}.json").unlink()
    (part / "metrics" / f"{gone}.csv").unlink()
    kept_bytes = (part / "runs" / f"{kept}.json").read_bytes()
    plan = subprocess.run(
        vebench_run(tiny, part, cache, "--dry-run"), capture_output=True, text=True, timeout=300
    )
    assert "train seeds 1 (done 0; the group is trained in full)" in plan.stdout
    fill = subprocess.run(
        vebench_run(tiny, part, cache), capture_output=True, text=True, timeout=900
    )
    assert fill.returncode == 0, fill.stderr[-3000:]
    assert "1 complete, 0 diverged, 0 failed, 3 skipped" in fill.stdout
    assert (part / "runs" / f"{kept}.json").read_bytes() == kept_bytes
    assert not list((part / ".work").glob("*"))
    assert_same_results(part, ref)


def test_a_killed_group_resumes_from_its_parked_checkpoint_with_the_numbers_of_an_uninterrupted_run(
    tiny, reference, tmp_path
):
    """SIGKILL once the first group's checkpoint after interval 1 is saved (`vebench status`,
    the runner stopped, says so), `vebench park` and the machine-local DIR/.work deleted (a
    clone of a commit of the store): the same command resumes that group from the parked
    checkpoint (interval 1 is not trained again), the store equals the uninterrupted run's,
    bit for bit (wall times aside), and the parked checkpoint is gone."""
    (ref, cache), out = reference, tmp_path / "out"
    cmd = vebench_run(tiny, out, cache, "--checkpoint-every", "1")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not list((out / ".work").glob("*/checkpoint/1/_CHECKPOINT_METADATA")):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.01)
    proc.send_signal(signal.SIGSTOP)  # --jobs 1: the group trains in this process
    (scale,), _ = status.store_status(out)
    first = suites.load(str(tiny)).scale("smoke").groups[0]
    assert scale.counts["running"] == 2, scale.counts
    assert scale.details[0].startswith(f"  running: {first.label}: ")
    assert f"pid {proc.pid} since " in scale.details[0]
    assert scale.details[0].endswith(", checkpoint after interval 1 of 2")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not list((out / "runs").glob("*.json"))
    # Parked (DIR/checkpoints, committed) and the machine-local DIR/.work lost, as on a clone
    parked = CliRunner().invoke(app, ["park", str(out)])
    assert parked.exit_code == 0, parked.output
    key = group_key(first)
    assert parked.output.startswith(
        f"parked {first.label} ({key}): checkpoint after interval 1, "
    ), parked.output
    assert parked.output.endswith("1 parked now, 1 in " + str(out / "checkpoints") + "\n")
    assert checkpoint.saved_intervals(out / "checkpoints" / key / "checkpoint") == 1
    again_parked = CliRunner().invoke(app, ["park", str(out)])  # nothing newer to park
    assert again_parked.output == f"0 parked now, 1 in {out / 'checkpoints'}\n"
    shutil.rmtree(out / ".work")
    waiting = CliRunner().invoke(app, ["status", str(out)]).output
    seeds = ", ".join(map(str, first.seeds))
    assert f"  parked: {first.label} (seeds {seeds}): checkpoint after interval 1, " in waiting
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "group 1: resumed from its checkpoint (1 intervals)" in again.stderr
    assert "interval 1/2" not in again.stderr.split("group 2/2")[0]  # not trained again
    runs = results.load_runs(out)
    assert sorted(runs.resumed_from_interval) == [0, 0, 1, 1]
    # a resumed run's line: its wall is this program's, its training is over both programs
    for run in runs[runs.resumed_from_interval == 1].itertuples():
        trained = sum(getattr(run, c) for c in results.PHASE_COLUMNS if hasattr(run, c))
        assert (
            f"run {run.run_id} seed {run.seed}: complete, final return {run.final_return:.1f}, "
            f"wall {run.wall_s:.0f}s (this program's, resumed after interval 1), "
            f"training {trained:.0f}s over all its programs"
        ) in again.stderr, again.stderr[-3000:]
    assert_same_results(out, ref)
    assert not list((out / ".work").glob("*"))  # checkpoints and claims cleared
    assert not list((out / "checkpoints").glob("*"))  # and the parked one, its group recorded


def start_until_staged(cmd: list[str], out: Path) -> tuple[subprocess.Popen, list[str]]:
    """Start `cmd`; return it and its child processes once a worker has staged a run."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 600
    while not list((out / ".work").glob("*/staging/runs")) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
    return proc, children.stdout.split()


def assert_gone(pids: list[str], what: str) -> None:
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{p}").exists() for p in pids):
        assert time.monotonic() < deadline, f"a worker outlived {what}"
        time.sleep(0.1)


def test_jobs_train_groups_in_parallel_with_the_numbers_of_one_at_a_time(tiny, reference, tmp_path):
    """`--jobs 2` trains both groups at once in worker processes: the same runs, statuses and
    metric values (bit for bit) as `--jobs 1`, nothing left in staging, each worker's progress
    echoed under its group's label."""
    (one, cache), two = reference, tmp_path / "two"
    done = subprocess.run(
        vebench_run(tiny, two, cache, "--jobs", "2"), capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "summary: 4 complete, 0 diverged, 0 failed, 0 skipped" in done.stdout
    assert "2 groups at once" in done.stderr and "[group 2] interval 2/2" in done.stderr
    assert not list((two / ".work").glob("*"))
    assert_same_results(two, one)
    assert (results.load_runs(two).process_cores == len(placement.schedulable_cores())).all()

    # --pin-workers (vebench.placement): on a host of 2 cores or more, each worker trains on a
    # core slice of its own, and a worker of one core runs XLA's Eigen on its calling thread.
    # (Its numbers are those of a process of its cores, so they are not compared with `one`.)
    pinned = tmp_path / "pinned"
    done = subprocess.run(
        vebench_run(tiny, pinned, cache, "--jobs", "2", "--pin-workers"),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "summary: 4 complete" in done.stdout
    slices = placement.core_slices(2, placement.schedulable_cores())
    rows = results.load_runs(pinned)
    if slices:
        assert "(one slice each)" in done.stderr
        assert sorted(rows.process_cores) == sorted(len(p) for p in slices for _ in range(2))
        one_core = rows.process_cores == 1
        assert rows.xla_flags[one_core].str.contains(placement.ONE_THREAD_FLAG).all()
    else:
        assert "unpinned (fewer cores than jobs)" in done.stderr

    # SIGKILL the runner while its workers train: the workers die with it (no orphan writes
    # into staging), and the same command completes the store with the same numbers.
    killed = tmp_path / "killed"
    proc, workers = start_until_staged(vebench_run(tiny, killed, cache, "--jobs", "2"), killed)
    assert workers
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert_gone(workers, "its runner")
    again = subprocess.run(
        vebench_run(tiny, killed, cache, "--jobs", "2"), capture_output=True, text=True, timeout=900
    )
    assert again.returncode == 0, again.stderr[-3000:]
    assert_same_results(killed, one)

    # SIGTERM (what schedulers send): the runner ends its workers and exits 143 promptly.
    termed = tmp_path / "termed"
    proc, workers = start_until_staged(vebench_run(tiny, termed, cache, "--jobs", "2"), termed)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    assert "interrupted (SIGTERM)" in proc.stderr.read()
    assert_gone(workers, "SIGTERM")


def test_sigterm_has_each_worker_save_its_groups_last_interval(tiny, reference, tmp_path):
    """SIGTERM to a `--jobs 2` runner once both workers have reported interval 1 of 6, with no
    periodic checkpoints (--checkpoint-every 0): the worker still training (at least the one
    that reported last: five intervals to go) saves its group's last completed interval
    before it ends (the runner waits for it), says so, and records nothing more; a group that
    had finished is recorded. The same command resumes the saved groups from there."""
    _, cache = reference
    suite = tmp_path / "six.toml"
    suite.write_text(
        tiny.read_text().replace("steps = 600", "steps = 1800").replace("evals = 2", "evals = 6")
    )
    groups = suites.load(str(suite)).scale("smoke").groups
    out = tmp_path / "out"
    cmd = vebench_run(suite, out, cache, "--jobs", "2", "--checkpoint-every", "0")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen, lines = set(), []
    while seen != {"[group 1]", "[group 2]"}:
        line = proc.stderr.readline()
        assert line, "".join(lines[-30:])
        lines.append(line)
        seen |= {g for g in ("[group 1]", "[group 2]") if f"{g} interval 1/6" in line}
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 143
    err = "".join(lines) + proc.stderr.read()
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err, err[-3000:]
    recorded = results.completed_run_ids(out)
    saved = {}
    for g in groups:
        k = checkpoint.saved_intervals(locks.group_dir(out, group_key(g)) / "checkpoint")
        if set(g.run_ids()) <= recorded:
            assert k == 0, g.label  # a recorded group's checkpoint is gone
        else:
            assert not set(g.run_ids()) & recorded and 1 <= k < 6, (g.label, k, err[-3000:])
            saved[g.label] = k
    assert saved and err.count("checkpoint after interval ") == len(saved)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count("resumed from its checkpoint") == len(saved)
    runs = results.load_runs(out)
    assert len(runs) == 4 and (runs.status == "complete").all()
    resumed = runs[runs.resumed_from_interval > 0]
    assert sorted(resumed.resumed_from_interval) == sorted(
        k for k in saved.values() for _ in (0, 1)
    )


@pytest.mark.parametrize("jobs", ["0", "-1", "1025", "two"])
def test_bad_jobs_exit_2_writing_nothing(tiny, tmp_path, jobs):
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["run", str(tiny), "--scale", "smoke", "--out", str(out), "--jobs", jobs]
    )
    assert result.exit_code == 2 and "--jobs" in result.output, result.output
    assert not out.exists()


def test_default_jobs_is_bounded_by_cores_and_memory(tiny, tmp_path, monkeypatch):
    plans = runner.plan(suites.load(str(tiny)).scale("smoke"), tmp_path)
    need = runner.group_memory_bytes(plans[0])
    assert need > runner.WORKER_BASE_BYTES
    monkeypatch.setattr(runner.os, "sched_getaffinity", lambda pid: set(range(8)))
    monkeypatch.setattr(runner, "available_memory_bytes", lambda: 10 * need)
    assert runner.default_jobs(plans) == 2  # two groups to train
    monkeypatch.setattr(runner, "available_memory_bytes", lambda: need + need // 2)
    assert runner.default_jobs(plans) == 1  # room for one
    monkeypatch.setattr(runner, "available_memory_bytes", lambda: need // 2)
    assert runner.default_jobs(plans) == 1  # never zero
    # Every kind of group (models, Hopper, target analysis) has an estimate.
    smoke = runner.plan(suites.load("smoke").scale("smoke"), tmp_path)
    monkeypatch.setattr(runner, "available_memory_bytes", lambda: 10**12)
    assert runner.default_jobs(smoke) == min(8, len(smoke))  # no more than its groups
    assert all(runner.group_memory_bytes(p) > runner.WORKER_BASE_BYTES for p in smoke)


def test_a_group_stopped_for_its_stop_time_records_nothing_and_the_runner_goes_on(
    tiny, tmp_path, monkeypatch
):
    """Each group's training stops before its interval 2 (`StoppedForTime`): the runner says so
    for each group (it goes on to the next: that one's intervals may be shorter), records
    nothing, releases the claims, keeps the groups to train, and exits 75 (EX_TEMPFAIL)."""

    class StopsAfterOneInterval:
        def train(self, seeds, on_interval, ckpt):
            raise checkpoint.StoppedForTime(1, 80.0, 10.0, str(ckpt.directory))

    monkeypatch.setattr("vebench.experiment.make_train", lambda spec: StopsAfterOneInterval())
    scale = suites.load(str(tiny)).scale("smoke")
    lines: list[str] = []
    summary = runner.run_scale(scale, tmp_path, lines.append, stop_at=2e9)
    assert (summary.stopped, summary.complete, summary.failed) == (4, 0, 0)
    assert summary.exit_code == runner.STOPPED_EXIT == 75
    assert summary.line().endswith(", 4 stopped for --stop-after (run again to resume)")
    for i, group in enumerate(scale.groups, 1):
        directory = tmp_path / ".work" / group_key(group) / "checkpoint"
        assert (
            f"  group {i}: stopped before interval 2: expected to take 80s, 10s left; "
            f"checkpoint after interval 1 kept in {directory}; nothing of it recorded, run "
            "again to resume (--stop-after)"
        ) in lines, lines
        with locks.claim_group(tmp_path, group_key(group)) as claim:
            assert claim is not None  # released
    assert results.completed_run_ids(tmp_path) == set()
    assert [p.todo for p in runner.plan(scale, tmp_path)] == [(0, 1), (0, 1)]


def test_stop_after_ends_an_interval_still_running_at_the_limit(tiny, reference, tmp_path):
    """`--stop-after 1s`: the limit passes while the first group's first interval (whose
    length nothing gives in advance) is being compiled or trained; the command says so and
    ends as SIGTERM ends it (status 143), recording nothing."""
    _, cache = reference
    out = tmp_path / "out"
    done = subprocess.run(
        vebench_run(tiny, out, cache, "--stop-after", "1s"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 143, done.stderr[-3000:]
    assert "vebench: --stop-after 1s reached inside an interval: stopping" in done.stderr
    assert "interrupted (SIGTERM): the runs written so far are kept" in done.stderr
    assert results.completed_run_ids(out) == set()


def test_a_run_that_raises_is_recorded_failed_and_retried(tiny, tmp_path, monkeypatch):
    def broken(spec):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr("vebench.experiment.make_train", broken)
    scale = suites.load(str(tiny)).scale("smoke")
    lines: list[str] = []
    summary = runner.run_scale(scale, tmp_path, lines.append)
    assert (summary.failed, summary.complete, summary.exit_code) == (4, 0, 1)
    runs = results.load_runs(tmp_path)
    assert set(runs.status) == {"failed"} and runs.error.str.contains("simulated failure").all()
    plans = runner.plan(scale, tmp_path)
    assert [p.todo for p in plans] == [(0, 1), (0, 1)] == [p.failed_before for p in plans]
    assert "(failed before: 0,1)" in runner.format_plan(scale, plans, tmp_path)
    summary = runner.run_scale(scale, tmp_path, lines.append)  # retried, fails again
    assert (summary.failed, summary.skipped) == (4, 0)
    assert len(results.load_runs(tmp_path)) == 4  # rewritten, not duplicated

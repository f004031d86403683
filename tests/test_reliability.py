"""Nothing lost, nothing silently wrong: outputs checked before work, write errors as one line,
a damaged store reported and retrained (never crashing, never silently pooled), SIGTERM as
SIGINT, and an installed package that finds its suites and says where its code came from.

Most checks need no training: bad outputs are refused before it, and stores are written by hand
through `results.write_run`."""

import errno
import json
import os
import pickle
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from vebench import interrupts, results, runner
from vebench import suite as suites
from vebench.cli import app, parse_duration
from vebench.spec import RunSpec, run_id

VEBENCH = Path(sys.executable).parent / "vebench"
SPEC = RunSpec(env="point_mass", steps=600, min_replay=256, evals=2).resolve()


def write_store(out: Path, seeds=(0, 1, 2), spec: RunSpec = SPEC) -> list[str]:
    """A store of one run per seed with two evaluations each; returns the run ids."""
    ids = []
    for seed in seeds:
        rid = run_id(spec, seed)
        row = {
            "run_id": rid,
            "seed": seed,
            "method": spec.method,
            **spec.to_dict(),
            "status": "complete",
            "final_return": 10.0 + seed,
            "wall_s": 1.0,
            "compile_s": 0.5,
            "git_commit": "test",
            "versions": "{}",
            "device": "cpu:cpu",
            "started_at": "2026-12-14T00:00:00+00:00",
            "finished_at": "2026-12-14T00:01:00+00:00",
            "program_seeds": ",".join(map(str, seeds)),
            "suite": "",
            "scale": "",
            "error": "",
        }
        row["hidden"], row["model_hidden"] = str(spec.hidden), str(spec.model_hidden)
        metrics = pd.DataFrame(
            {
                "run_id": rid,
                "env_step": [300, 600],
                "metric": "eval_return",
                "value": [5.0 + seed, 10.0 + seed],
            }
        )
        results.write_run(out, row, metrics)
        ids.append(rid)
    results.consolidate(out)
    return ids


def one_line_error(result, fragment: str) -> None:
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and fragment in lines[0], result.output


# ----- outputs checked before any work ------------------------------------------------------
@pytest.mark.parametrize(
    "args",
    [
        ["train", "--env", "point_mass", "--steps", "600", "--evals", "1", "--out", "/proc/x"],
        ["train", "--env", "point_mass", "--out", "{file}/sub"],
        ["run", "smoke", "--scale", "smoke", "--out", "/proc/x", "--dry-run"],
        ["run", "smoke", "--scale", "smoke", "--only", "expansion=none", "--out", "/proc/x"],
        ["report", "{store}", "--out", "/proc/x"],
        ["report", "{store}", "--out", "{file}/sub"],
        ["time-table", "{store}", "--csv", "{file}/t.csv"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, args):
    store, afile = tmp_path / "store", tmp_path / "afile"
    write_store(store)
    afile.write_text("keep me")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    args = [a.format(store=store, file=afile) for a in args]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    one_line_error(result, "cannot be written" if "/proc" in " ".join(args) else "which is a file")
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    assert afile.read_text() == "keep me"


def test_a_write_error_after_the_checks_is_one_line_with_its_own_exit_status(tmp_path, monkeypatch):
    store = tmp_path / "store"
    write_store(store)
    real_replace = os.replace

    def disk_full(src, dst):
        if str(dst).endswith("index.html"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(results.os, "replace", disk_full)
    result = CliRunner().invoke(app, ["report", str(store), "--out", str(tmp_path / "rep")])
    assert result.exit_code == 3, result.output
    errors = [line for line in result.output.splitlines() if "error" in line]
    assert len(errors) == 1 and "No space left on device" in errors[0] and "index.html" in errors[0]
    assert not list((tmp_path / "rep").glob(".*.tmp"))  # no temporary file left behind
    assert len(results.load_runs(store)) == 3  # the store is untouched


# ----- a damaged store ------------------------------------------------------------------------
DAMAGES = {
    "truncated record": lambda s, r: (s / "runs" / f"{r}.json").write_text('{"run_id": "'),
    "empty record": lambda s, r: (s / "runs" / f"{r}.json").write_text(""),
    "record not an object": lambda s, r: (s / "runs" / f"{r}.json").write_text("[1, 2]"),
    "metrics deleted": lambda s, r: (s / "metrics" / f"{r}.csv").unlink(),
    "metrics cut mid-line": lambda s, r: (s / "metrics" / f"{r}.csv").write_text(
        (s / "metrics" / f"{r}.csv").read_text()[:-9]
    ),
    "metrics garbage line": lambda s, r: (s / "metrics" / f"{r}.csv").write_text(
        (s / "metrics" / f"{r}.csv").read_text() + "garbage,,\n"
    ),
    "metrics binary": lambda s, r: (s / "metrics" / f"{r}.csv").write_bytes(b"\xff\xfe\x00\x81"),
    "metrics value changed": lambda s, r: (s / "metrics" / f"{r}.csv").write_text(
        (s / "metrics" / f"{r}.csv").read_text().replace("10.0", "99.0")
    ),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_damaged_run_is_reported_left_out_and_retrained(tmp_path, damage):
    store = tmp_path / "store"
    ids = write_store(store)
    DAMAGES[damage](store, ids[0])
    contents = results.read_store(store)
    assert [d.run_id for d in contents.damaged] == [ids[0]]
    assert sorted(contents.rows) == sorted(ids[1:])
    assert results.completed_run_ids(store) == set(ids[1:])  # so `vebench run` trains it again
    # The report says so and computes nothing from it.
    rep = tmp_path / "rep"
    result = CliRunner().invoke(app, ["report", str(store), "--out", str(rep)])
    assert result.exit_code == 0, result.output
    assert f"missing: run {ids[0]} damaged" in result.output
    summary = pd.read_csv(rep / "summary.csv")
    assert summary.runs.tolist() == [2] and summary.seeds.tolist() == ["1,2"]
    assert summary.final_iqm.tolist() == [pytest.approx(11.5)]  # seeds 1 and 2: 11, 12
    # `vebench verify` lists it; `time-table` does not crash.
    verify = CliRunner().invoke(app, ["verify", str(store)])
    assert verify.exit_code == 1 and f"run {ids[0]} damaged" in verify.output
    table = CliRunner().invoke(app, ["time-table", str(store), "--csv", str(tmp_path / "t.csv")])
    assert table.exit_code == 0, table.output


def test_the_runner_plans_a_damaged_run_again(tmp_path):
    suite_file = tmp_path / "tiny.toml"
    suite_file.write_text(
        'description = "one group"\nseeds = 2\n[fixed]\nenv = "point_mass"\n'
        'steps = 600\nmin_replay = 256\nevals = 2\n[[methods]]\nexpansion = "none"\n'
        "[scales.smoke]\n"
    )
    scale = suites.load(str(suite_file)).scale("smoke")
    group = scale.groups[0]
    store = tmp_path / "store"
    ids = write_store(store, seeds=group.seeds, spec=group.spec)
    assert runner.plan(scale, store)[0].todo == ()
    (store / "metrics" / f"{ids[1]}.csv").unlink()
    plan = runner.plan(scale, store)[0]
    assert plan.todo == (1,) and plan.damaged == (1,) and plan.done == (0,)
    assert "(damaged: 1; retrained)" in runner.format_plan(scale, [plan], store)


def test_a_clean_store_verifies(tmp_path):
    write_store(tmp_path / "store")
    result = CliRunner().invoke(app, ["verify", str(tmp_path / "store")])
    assert result.exit_code == 0 and "3 runs pass, 0 damaged" in result.output


def test_the_record_vouches_for_its_metrics_file(tmp_path):
    rid = write_store(tmp_path)[0]
    row = json.loads((tmp_path / "runs" / f"{rid}.json").read_text())
    raw = (tmp_path / "metrics" / f"{rid}.csv").read_bytes()
    import hashlib

    assert row["metrics_rows"] == 2 and row["metrics_sha256"] == hashlib.sha256(raw).hexdigest()


# ----- signals, usage errors, the installed package --------------------------------------------
def test_sigterm_interrupts_train_like_sigint_and_does_not_wait_for_the_next_interval(tmp_path):
    """SIGTERM after the first interval: exit 143 with the interrupted line, nothing recorded,
    and at once. The runner dispatches the next interval before it reports the last one, and an
    interpreter that exits with a program in flight waits for it (44 s here before the fix, with
    intervals of 38 s)."""
    proc = subprocess.Popen(
        [
            str(VEBENCH),
            "train",
            "--env",
            "point_mass",
            "--steps",
            "40000",
            "--evals",
            "8",
            "--out",
            str(tmp_path / "out"),
            "--cache-dir",
            str(tmp_path / "cache"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 600
    line = ""
    while "interval 1/8" not in line and time.monotonic() < deadline:
        line = proc.stderr.readline()
        assert line or proc.poll() is None, "train ended before its first interval"
    interval_s = float(line.rsplit(",", 1)[1].strip().rstrip("s"))
    proc.send_signal(signal.SIGTERM)
    sent = time.monotonic()
    _, err = proc.communicate(timeout=600)
    took = time.monotonic() - sent
    assert proc.returncode == 143, err
    assert "interrupted (SIGTERM)" in err and "run the same command again" in err
    assert not (tmp_path / "out" / "runs").exists()
    # At once: the main thread's own path (well under a second), or the watcher's after its
    # grace when the signal found the main thread inside the interval's program.
    assert took < max(interval_s / 3, interrupts.GRACE_S + 2.0), (took, interval_s)


SPIN_FOREVER = """
import jax, jax.numpy as jnp


def announce():  # runs on XLA's thread, while the main thread waits on the program
    print("running", flush=True)


def body(v):
    jax.lax.cond(v[0] == 0.0, lambda: jax.debug.callback(announce), lambda: None)
    return v + 1.0


spin = jax.jit(lambda x: jax.lax.while_loop(lambda v: v[0] >= 0, body, x))
spin(jnp.zeros(1)).block_until_ready()
"""
WITH_INTERRUPTS = """
from vebench import interrupts
interrupts.install("what was kept")
"""
# Python busy between two programs: the main thread would run a signal's handler at once.
PYTHON_FOREVER = """
import time
print("running", flush=True)
while True:
    time.sleep(0.001)
"""
# A scheduler's handler as submitit's: it checkpoints (a second here), requeues the job and
# calls sys.exit(-1).
WITH_A_SCHEDULER_HANDLER = """
import signal, sys, time
from vebench import interrupts


def checkpoint_and_requeue(signum, frame):
    print("checkpointed and requeued", flush=True)
    time.sleep(1.0)
    sys.exit(-1)


signal.signal(signal.SIGUSR2, checkpoint_and_requeue)
interrupts.act_at_once(signal.SIGUSR2)
"""


def _signal_a_spinning_process(
    prelude: str, sig: signal.Signals, body: str = SPIN_FOREVER
) -> tuple[int, str, str]:
    """Start `body` (SPIN_FOREVER: a program that never returns) after `prelude`, send `sig`
    once it says it runs (for SPIN_FOREVER, once its callback has returned, so that the signal
    cannot land in Python), and return the process's (status, stdout after the announcement,
    stderr); it must end within 60 s."""
    proc = subprocess.Popen(
        [sys.executable, "-c", prelude + body],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 300)
        assert ready and proc.stdout.readline() == "running\n", "the program did not start"
        time.sleep(2.0)  # the callback returns: the main thread is back inside the program
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    return proc.returncode, out, err


@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_ends_a_process_whose_main_thread_waits_on_a_program(sig, status):
    """The main thread blocked in a program that never returns (Python would run the signal's
    handler only after it): the watcher prints the line and ends the process after its grace.
    The child starts with SIGINT at its default: a process started in the background by a
    script (`cmd &`) inherits SIGINT ignored, and Python then installs no handler for it."""
    returncode, _, err = _signal_a_spinning_process(WITH_INTERRUPTS, sig)
    assert returncode == status, err
    assert err.strip().endswith(f"interrupted ({sig.name}): what was kept"), err


@pytest.mark.parametrize("body", [SPIN_FOREVER, PYTHON_FOREVER], ids=["in-a-program", "in-python"])
def test_a_scheduler_signal_runs_its_handler_at_once_and_once(body):
    """Slurm's SIGUSR2 to a job whose main thread waits on an interval that never returns, or
    runs Python: submitit's kind of handler runs at once in the watcher thread (it checkpoints
    and requeues) and only there (before, the main thread also ran it when it next ran Python,
    and the second requeue failed), and its sys.exit(-1) ends the process with status 255, as
    from the main thread."""
    returncode, out, err = _signal_a_spinning_process(
        WITH_A_SCHEDULER_HANDLER, signal.SIGUSR2, body
    )
    assert returncode == 255, err
    assert out == "checkpointed and requeued\n", (out, err)


# A training's checkpoint with the state of interval 1 offered but not saved (saves only when
# asked: every=0), active while the body runs; {directory} is filled in by the test.
WITH_AN_ACTIVE_CHECKPOINT = """
import numpy as np, jax.numpy as jnp
from vebench import checkpoint, interrupts
ckpt = checkpoint.TrainCheckpoint({directory!r}, 0, "fingerprint")
ckpt.offer(1, {{"w": jnp.arange(3.0)}}, [{{"loss": np.array([0.5])}}], {{}}, last=False)
with interrupts.interruptible("what was kept"), checkpoint.active(ckpt):
"""


RESTORE = """
import jax, jax.numpy as jnp
from vebench import checkpoint
abstract = {{"w": jax.ShapeDtypeStruct((3,), jnp.float32)}}
done, state, rows, _ = checkpoint.TrainCheckpoint({directory!r}, 0, "fingerprint").restore(abstract)
print(done, state["w"].tolist(), rows[0]["loss"].tolist())
"""


@pytest.mark.parametrize("body", [SPIN_FOREVER, PYTHON_FOREVER], ids=["in-a-program", "in-python"])
@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_an_interrupted_training_saves_its_last_completed_interval(tmp_path, body, sig, status):
    """Ctrl-C or SIGTERM while a training's main thread waits on an interval's program (the
    watcher saves) or runs Python (the interrupt leaving the training saves, or the watcher,
    whichever is first): the state of the last completed interval, not yet checkpointed, is
    saved before the process ends, said once, and restores."""
    from vebench import checkpoint

    directory = tmp_path / "checkpoint"
    prelude = WITH_AN_ACTIVE_CHECKPOINT.format(directory=str(directory))
    indented = "".join(f"    {line}\n" if line else "\n" for line in body.splitlines())
    returncode, _, err = _signal_a_spinning_process(prelude, sig, indented)
    assert returncode == status, err
    assert err.count(f"checkpoint after interval 1 kept in {directory}: run again to resume") == 1
    assert err.strip().endswith(f"interrupted ({sig.name}): what was kept"), err
    assert checkpoint.saved_intervals(directory) == 1
    # Restored in a process of its own: this one forks its next children, so it imports no JAX.
    restored = subprocess.run(
        [sys.executable, "-c", RESTORE.format(directory=str(directory))],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert restored.stdout == "1 [0.0, 1.0, 2.0] [0.5]\n", restored.stderr[-3000:]


def test_an_interrupt_save_returns_only_once_its_line_is_written(tmp_path, monkeypatch):
    """The watcher and the main thread both save an interrupted training; the second to come
    may end the process as soon as its call returns, so that call must wait for the first's
    line (CI once ended a process between the watcher's save and its line)."""
    from vebench import checkpoint

    ckpt = checkpoint.TrainCheckpoint(tmp_path, 0, "fingerprint")
    monkeypatch.setattr(ckpt, "save_latest", lambda: 1)  # interval 1 is saved; no orbax here
    written, writing = [], threading.Event()

    def slow_say(line: str) -> None:
        writing.set()
        time.sleep(0.5)
        written.append(line)

    monkeypatch.setattr(checkpoint, "_say", slow_say)
    watcher = threading.Thread(target=ckpt.save_for_interrupt)
    watcher.start()
    assert writing.wait(10)
    ckpt.save_for_interrupt()  # the main thread's, as the interrupt leaves the training
    assert written == [f"checkpoint after interval 1 kept in {tmp_path}: run again to resume"]
    watcher.join(10)


def test_a_stop_time_stops_only_an_interval_whose_margin_does_not_fit(tmp_path, monkeypatch):
    """100 s left before the stop time: an interval expected to take 80 s fits (1.25 x 80 =
    100 s), one of 80.1 s does not: the state of the intervals done is saved and
    `StoppedForTime` says what and why, and survives pickling (a `--jobs` worker raises it to
    the runner). Without a stop time nothing stops."""
    from vebench import checkpoint

    assert checkpoint.STOP_MARGIN == 1.25
    ckpt = checkpoint.TrainCheckpoint(tmp_path, 0, "fingerprint", stop_at=1000.0)
    saves = []
    monkeypatch.setattr(ckpt, "save_latest", lambda: saves.append(3) or 3)  # no orbax here
    monkeypatch.setattr(checkpoint, "_now", lambda: 900.0)
    ckpt.stop_if_late(3, 80.0)
    assert saves == []
    with pytest.raises(checkpoint.StoppedForTime) as stop:
        ckpt.stop_if_late(3, 80.1)
    assert saves == [3]
    line = (
        f"stopped before interval 4: expected to take 80s, 100s left; checkpoint after "
        f"interval 3 kept in {tmp_path}"
    )
    assert str(stop.value) == line
    again = pickle.loads(pickle.dumps(stop.value))
    assert (again.done, again.expected_s, again.left_s, str(again)) == (3, 80.1, 100.0, line)
    checkpoint.TrainCheckpoint(tmp_path, 0, "fingerprint").stop_if_late(3, 1e9)


@pytest.mark.parametrize(
    "text,seconds",
    [("5400", 5400), ("45s", 45), ("90m", 5400), ("2h", 7200), ("2h30m", 9000), ("1h5m30s", 3930)],
)
def test_a_duration_is_seconds_or_hours_minutes_seconds(text, seconds):
    assert parse_duration(text) == seconds


@pytest.mark.parametrize("text", ["0", "0m", "", "2x", "m", "30m2h", "-5m", "1.5h", "2 h"])
def test_stop_after_refuses_a_bad_duration_with_exit_2_writing_nothing(tiny, tmp_path, text):
    with pytest.raises(ValueError):
        parse_duration(text)
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["run", str(tiny), "--scale", "smoke", "--out", str(out), "--stop-after", text]
    )
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert lines[0].startswith(f"vebench: error: bad --stop-after {text!r}; allowed: a duration")
    assert not out.exists()


def test_stop_after_is_refused_with_slurm_which_has_its_own_limit(tiny, tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app,
        ["run", str(tiny), "--scale", "smoke", "--out", str(out), "--executor", "slurm"]
        + ["--stop-after", "1h"],
    )
    assert result.exit_code == 2, result.output
    assert "--stop-after is for --executor local; with slurm: --time-limit" in result.output
    assert not out.exists()


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["train", "--horizon", "abc"], "Invalid value for '--horizon'"),
        (["run", "smoke"], "Missing option '--scale'"),
        (["train", "--bogus"], "No such option: --bogus"),
        (["train", "--seeds", "0-999999999999"], "more than 1000 seeds"),
        (["train", "--seeds", "3-1,5"], "range '3-1' is reversed"),
    ],
)
def test_usage_errors_are_one_line_with_status_2(args, fragment):
    done = subprocess.run([str(VEBENCH), *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("vebench: error: ") and fragment in lines[0]


def test_importing_vebench_changes_no_global_state_and_prints_nothing():
    code = (
        "import os, sys, matplotlib\n"
        "os.umask(0o027)\n"
        "before = matplotlib.rcParams._get('backend')\n"
        "import vebench.cli, vebench.results, vebench.report.write, vebench.report.figures\n"
        "from vebench.envs import make_env\n"
        "make_env('hopper')\n"
        "assert os.umask(0o027) == 0o027, 'umask changed'\n"
        "assert matplotlib.rcParams._get('backend') == before, 'backend changed'\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""  # no "Failed to import warp" on stdout


def test_a_wheel_installs_and_finds_its_suites(tmp_path):
    """Build the wheel, install it (without dependencies) in a fresh virtual environment that
    borrows this one's dependencies, and use it from outside the checkout."""
    import shutil

    repo = Path(__file__).resolve().parent.parent
    source = tmp_path / "source"  # setuptools builds in the source tree: build a copy of it
    shutil.copytree(
        repo,
        source,
        ignore=shutil.ignore_patterns(
            ".venv*", ".git", "build", "results", "reports", "*.egg-info", "__pycache__", ".*cache*"
        ),
    )
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
            str(source),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    wheel = next(wheels.glob("vebench-*.whl"))
    env_dir = tmp_path / "fresh"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True)
    site = next(env_dir.glob("lib/python*/site-packages"))
    deps = next(Path(sys.prefix).glob("lib/python*/site-packages"))
    (site / "borrowed-deps.pth").write_text(f"{deps}\n")  # a path entry: its .pth files stay off
    install = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(env_dir / "bin" / "python"),
            "install",
            "--no-deps",
            "-q",
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if install.returncode != 0:  # older pip without --python: unpack the wheel into the env
        import zipfile

        zipfile.ZipFile(wheel).extractall(site)
    python = env_dir / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("VEBENCH_SUITES", "PYTHONPATH")}
    probe = subprocess.run(
        [
            str(python),
            "-c",
            # vebench.report.write imports every report module: a subpackage left out of
            # pyproject's packages fails here.
            "import vebench, vebench.suite as s, vebench.results as r, vebench.report.write;"
            "print(vebench.__file__); print(s.available()); print(r.source_commit())",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )
    assert probe.returncode == 0, probe.stderr
    where, names, commit = probe.stdout.splitlines()[-3:]
    assert str(site) in where and str(repo) not in where
    assert "smoke" in names and "diminishing-horizon" in names
    assert commit.startswith("unknown (installed package")
    cli = [str(python), "-c", "from vebench.cli import run; run()"]
    listing = subprocess.run(
        [*cli, "list"], capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env
    )
    assert listing.returncode == 0 and "diminishing-horizon" in listing.stdout, listing.stderr
    dry = subprocess.run(
        [*cli, "run", "smoke", "--scale", "smoke", "--dry-run", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )
    assert dry.returncode == 0 and "runs done" in dry.stdout, dry.stderr
    assert not (tmp_path / "o").exists()


def test_a_field_filtered_twice_is_refused_and_list_fields_can_be_filtered(tmp_path):
    twice = CliRunner().invoke(
        app,
        [
            "run",
            "smoke",
            "--scale",
            "smoke",
            "--dry-run",
            "--out",
            str(tmp_path / "o"),
            "--only",
            "env=hopper",
            "--only",
            "env=inverted_pendulum",
        ],
    )
    assert twice.exit_code == 2
    one_line_error(twice, "--only env given twice")
    listed = CliRunner().invoke(
        app,
        [
            "run",
            "smoke",
            "--scale",
            "smoke",
            "--dry-run",
            "--out",
            str(tmp_path / "o"),
            "--only",
            "hidden=[32,32]",
            "--only",
            "env=hopper",
        ],
    )
    assert listed.exit_code == 0, listed.output
    assert "on hopper" in listed.output and "on inverted_pendulum" not in listed.output
    assert not (tmp_path / "o").exists()

"""Many writers, one store: the consolidated tables are appended (never a duplicate or lost
row, whatever the interleaving or a kill half way through an append), group claims keep two
writers from training one group, and concurrent `vebench run`s fill one store with exactly the
numbers of a single uninterrupted run."""

import json
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
from tiny_suite import assert_same_results, vebench_run

from vebench import locks, results


def synthetic_run(out: Path, run_id: str, n: int = 3, value: float = 0.5, **extra) -> None:
    """Write one run record and its metrics (n rows) as the trainer would."""
    metrics = pd.DataFrame(
        {
            "run_id": [run_id] * n,
            "env_step": list(range(n)),
            "metric": ["eval_return"] * n,
            "value": [value + i for i in range(n)],
        }
    )
    row = {"run_id": run_id, "seed": 0, "status": "complete", "final_return": value, **extra}
    results.write_run(out, row, metrics)


def table_rows(out: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    return results.read_table(out / "runs.csv"), results.read_table(out / "metrics.csv")


def assert_tables_match_run_files(out: Path) -> None:
    """runs.csv has each run exactly once and metrics.csv exactly the per-run files' rows."""
    runs, metrics = table_rows(out)
    store = results.read_store(out)
    assert runs.run_id.is_unique and set(runs.run_id) == set(store.rows)
    expected = results.metrics_frame(list(store.metrics.values()))
    key = ["run_id", "env_step", "metric"]
    got = metrics.sort_values(key).reset_index(drop=True)
    want = expected.sort_values(key).reset_index(drop=True)
    assert not got.duplicated(key).any()
    pd.testing.assert_frame_equal(got, want, check_dtype=False)


def test_appends_add_new_runs_once_and_equal_a_rebuild(tmp_path):
    for i in range(3):
        synthetic_run(tmp_path, f"r{i}", value=i)
        results.consolidate(tmp_path, [f"r{i}"])
    results.consolidate(tmp_path, ["r0", "r1", "r2"])  # already in: nothing appended
    runs, metrics = table_rows(tmp_path)
    assert list(runs.run_id) == ["r0", "r1", "r2"] and len(metrics) == 9
    assert metrics.value.tolist() == [0, 1, 2, 1, 2, 3, 2, 3, 4]  # value i + step
    appended = [(tmp_path / t).read_bytes() for t in ("runs.csv", "metrics.csv")]
    results.consolidate(tmp_path)  # a full rebuild writes the same bytes
    assert [(tmp_path / t).read_bytes() for t in ("runs.csv", "metrics.csv")] == appended


def test_a_killed_append_and_a_torn_log_line_are_cut_off(tmp_path):
    synthetic_run(tmp_path, "r0")
    results.consolidate(tmp_path, ["r0"])
    good = [(tmp_path / t).read_bytes() for t in ("runs.csv", "metrics.csv")]
    # A writer killed half way: part of a row in each table and half a log line.
    with open(tmp_path / "metrics.csv", "ab") as f:
        f.write(b"rX,0,eval_ret")
    with open(tmp_path / "runs.csv", "ab") as f:
        f.write(b"rX,0,compl")
    with open(tmp_path / ".tables.log", "ab") as f:
        f.write(b'{"run_id": "rX", "sha"')
    synthetic_run(tmp_path, "r1")
    results.consolidate(tmp_path, ["r1"])
    assert (tmp_path / "metrics.csv").read_bytes().startswith(good[1])
    assert b"rX" not in (tmp_path / "metrics.csv").read_bytes()
    assert b"rX" not in (tmp_path / "runs.csv").read_bytes()
    assert_tables_match_run_files(tmp_path)
    log = [json.loads(line) for line in (tmp_path / ".tables.log").read_text().splitlines()]
    assert [e["run_id"] for e in log] == ["r0", "r1"]


def test_a_replaced_table_a_retrained_run_and_a_new_column_rebuild(tmp_path):
    for i in range(2):
        synthetic_run(tmp_path, f"r{i}")
    results.consolidate(tmp_path, ["r0", "r1"])
    # Replaced by another program (a new inode, other contents): rebuilt, not extended.
    results.atomic_write(tmp_path / "metrics.csv", "run_id,env_step,metric,value\n")
    synthetic_run(tmp_path, "r2")
    results.consolidate(tmp_path, ["r2"])
    assert_tables_match_run_files(tmp_path)
    # A run retrained with other numbers: its old rows go, no duplicates.
    synthetic_run(tmp_path, "r1", value=7.0)
    results.consolidate(tmp_path, ["r1"])
    assert_tables_match_run_files(tmp_path)
    assert table_rows(tmp_path)[1].query("run_id == 'r1'").value.tolist() == [7.0, 8.0, 9.0]
    # A row with a column the header lacks: the header grows.
    synthetic_run(tmp_path, "r3", first_update_s=1.25)
    results.consolidate(tmp_path, ["r3"])
    runs, _ = table_rows(tmp_path)
    assert runs.set_index("run_id").first_update_s.to_dict()["r3"] == 1.25
    assert_tables_match_run_files(tmp_path)


def _writer(out: str, ids: list[str], go) -> None:
    go.wait()
    for run_id in ids:
        synthetic_run(Path(out), run_id, value=float(int(run_id[1:])))
        results.consolidate(Path(out), [run_id])


def test_concurrent_writers_lose_and_duplicate_no_row(tmp_path):
    """6 processes write 40 runs each into one store at once, 10 of each one's ids also written
    by another (the same run trained twice): every row of every run file is in the tables
    exactly once."""
    context = multiprocessing.get_context("spawn")
    go = context.Event()
    shares = [[f"r{w * 30 + i}" for i in range(40)] for w in range(6)]  # overlapping by 10
    procs = [context.Process(target=_writer, args=(str(tmp_path), s, go)) for s in shares]
    for p in procs:
        p.start()
    go.set()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    written = set().union(*shares)
    runs, metrics = table_rows(tmp_path)
    assert len(written) == 190 and set(runs.run_id) == written and len(runs) == 190
    assert len(metrics) == 3 * 190
    assert not metrics.duplicated(["run_id", "env_step", "metric"]).any()
    assert_tables_match_run_files(tmp_path)
    print(f"concurrent writers: 6 writers, {len(written)} runs, {len(metrics)} metric rows, 0 lost")


def test_a_group_claim_excludes_other_processes_and_dies_with_its_holder(tmp_path):
    probe = (
        "import sys, json; from pathlib import Path; from vebench import locks; "
        "print(json.dumps(locks.claim_holder(Path(sys.argv[1]), 'g')))"
    )

    def holder_seen_elsewhere():
        done = subprocess.run(
            [sys.executable, "-c", probe, str(tmp_path)], capture_output=True, text=True
        )
        return json.loads(done.stdout)

    with locks.claim_group(tmp_path, "g") as claim:
        assert claim is not None and claim.dir == tmp_path / ".work" / "g"
        seen = holder_seen_elsewhere()
        assert seen["pid"] == os.getpid() and seen["host"]
    assert holder_seen_elsewhere() is None
    # A holder killed with SIGKILL leaves no stale claim.
    hold = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from pathlib import Path; from vebench import locks\n"
            "with locks.claim_group(Path(sys.argv[1]), 'g') as c:\n"
            "    print('held', flush=True); time.sleep(600)",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert hold.stdout.readline().strip() == "held"
    with locks.claim_group(tmp_path, "g") as claim:
        assert claim is None
    assert holder_seen_elsewhere()["pid"] == hold.pid
    hold.kill()
    hold.wait()
    with locks.claim_group(tmp_path, "g") as claim:
        assert claim is not None


def test_concurrent_runners_fill_one_store_with_the_numbers_of_one_run(tiny, reference, tmp_path):
    """Three `vebench run`s of the tiny suite into one directory at once: each group is
    trained by exactly one of them (the others skip it as claimed), and the store equals an
    uninterrupted single run's, bit for bit."""
    (ref, cache), out = reference, tmp_path / "shared"
    procs = [
        subprocess.Popen(
            vebench_run(tiny, out, cache), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(3)
    ]
    outputs = [p.communicate(timeout=900) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [e[-2000:] for _, e in outputs]
    trained = sum(int(o.split("summary: ")[1].split(" complete")[0]) for o, _ in outputs)
    assert trained == 4  # no run trained twice
    assert_same_results(out, ref)
    assert not list((out / ".work").glob("*"))


def test_sacct_array_ids_expand_to_their_tasks():
    from vebench.slurm import _expand

    assert _expand("12") == ["12"] and _expand("12_3") == ["12_3"]
    assert _expand("12_[0-2,5%4]") == ["12_0", "12_1", "12_2", "12_5"]


def test_status_counts_runs_by_state_from_store_claims_and_jobs(
    tiny, reference, tmp_path, monkeypatch
):
    """The tiny suite's store with group 1 done; then group 2 claimed by a live process
    (running), its job pending (queued), its job cancelled (failed, with the log), nothing
    (missing)."""
    import shutil

    from vebench import slurm, status
    from vebench import suite as suites
    from vebench.group import group_key

    ref, _ = reference
    shutil.copytree(ref, tmp_path / "s")
    out = tmp_path / "s"
    g1, g2 = suites.load(str(tiny)).scale("smoke").groups
    for rid in g2.run_ids():
        (out / "runs" / f"{rid}.json").unlink()
    results.consolidate(out)

    def counts():
        (st,), _ = status.store_status(out)
        return st.counts, st.details

    assert counts()[0] == dict(complete=2, diverged=0, running=0, queued=0, failed=0, missing=2)
    with locks.claim_group(out, group_key(g2)):
        c, details = counts()
        assert c["running"] == 2 and c["missing"] == 0
        (line,) = details
        assert line.startswith(f"  running: {g2.label}: {os.uname().nodename} pid {os.getpid()} ")
        assert line.endswith(", no checkpoint yet")
    record = {"job_id": "7_1", "stderr": "/logs/7_1_0_log.err", "suite": "tiny", "scale": "smoke"}
    results.atomic_write(locks.group_dir(out, group_key(g2)) / "slurm.json", json.dumps(record))
    for state, counted in (("PENDING", "queued"), ("CANCELLED", "failed")):
        slurm_states = {"7_1": state}
        with monkeypatch.context() as patch:  # the scheduler, as if Slurm were here
            patch.setattr(slurm, "job_states", lambda ids: {i: slurm_states[i] for i in ids})
            patch.setattr(status.shutil, "which", lambda name: "/usr/bin/" + name)
            c, details = counts()
        assert c[counted] == 2 and c["missing"] == 0, (state, c)
        if counted == "failed":
            assert details == [
                f"  failed: {g2.label}: Slurm job 7_1 CANCELLED; log /logs/7_1_0_log.err"
            ]
    text = status.format_status(out, status.store_status(out)[0], "", 0)
    assert text.splitlines()[1].startswith("suite tiny, scale smoke: 4 runs: 2 complete")


def _store_without_group_2(tiny, reference, tmp_path):
    """A copy of the tiny suite's reference store without the runs of its group 2, and that
    group."""
    import shutil

    from vebench import suite as suites

    ref, _ = reference
    out = tmp_path / "s"
    shutil.copytree(ref, out)
    _, g2 = suites.load(str(tiny)).scale("smoke").groups
    for rid in g2.run_ids():
        (out / "runs" / f"{rid}.json").unlink()
    results.consolidate(out)
    return out, g2


def test_status_sees_a_group_run_with_other_seeds_by_its_runs(
    tiny, reference, tmp_path, monkeypatch
):
    """`vebench run ... --seeds 1` trains group 2's second seed as a group of its own (another
    key in DIR/.work): its claim makes that run running and leaves the other missing; a Slurm
    job of the one-seed group makes it queued."""
    import dataclasses
    import shutil

    from vebench import slurm, status
    from vebench.group import describe, group_key

    out, g2 = _store_without_group_2(tiny, reference, tmp_path)
    one = dataclasses.replace(g2, seeds=g2.seeds[1:])
    assert group_key(one) != group_key(g2) and one.run_ids() == g2.run_ids()[1:]
    work = locks.group_dir(out, group_key(one))
    with locks.claim_group(out, group_key(one)):
        results.atomic_write(work / "group.json", json.dumps(describe(one, {"scale": "smoke"})))
        (st,), _ = status.store_status(out)
        assert st.counts["running"] == 1 and st.counts["missing"] == 1, st.counts
        (line,) = st.details
        here = f"{os.uname().nodename} pid {os.getpid()} "
        assert line.startswith(f"  running: {g2.label} (seeds {g2.seeds[1]}): {here}")
        assert line.endswith(", no checkpoint yet")
        # and the other seed as a group of its own: a line per claim, each naming its seeds
        other = dataclasses.replace(g2, seeds=g2.seeds[:1])
        with locks.claim_group(out, group_key(other)):
            results.atomic_write(
                locks.group_dir(out, group_key(other)) / "group.json",
                json.dumps(describe(other, {"scale": "smoke"})),
            )
            (st,), _ = status.store_status(out)
            assert st.counts["running"] == 2 and st.counts["missing"] == 0, st.counts
            assert [d.split(": ")[1] for d in st.details] == [
                f"{g2.label} (seeds {g2.seeds[0]})",
                f"{g2.label} (seeds {g2.seeds[1]})",
            ], st.details
        shutil.rmtree(locks.group_dir(out, group_key(other)))
    record = {"job_id": "8_0", "stderr": "/logs/8_0.err", "suite": "tiny", "scale": "smoke"}
    record["run_ids"] = one.run_ids()
    results.atomic_write(work / "slurm.json", json.dumps(record))
    with monkeypatch.context() as patch:
        patch.setattr(slurm, "job_states", lambda ids: dict.fromkeys(ids, "PENDING"))
        patch.setattr(status.shutil, "which", lambda name: "/usr/bin/" + name)
        (st,), _ = status.store_status(out)
    assert st.counts["queued"] == 1 and st.counts["missing"] == 1, st.counts
    assert st.details == [f"  queued: {g2.label}: Slurm job 8_0 PENDING"]
    # The whole group submitted later, and that one-seed job cancelled: the run shared by both
    # follows the live job, whichever record is read first.
    record = {"job_id": "9_0", "stderr": "/logs/9_0.err", "suite": "tiny", "scale": "smoke"}
    record["run_ids"] = g2.run_ids()
    results.atomic_write(locks.group_dir(out, group_key(g2)) / "slurm.json", json.dumps(record))
    for live in ("9_0", "8_0"):
        job_states = {"9_0": "RUNNING", "8_0": "CANCELLED"}
        if live == "8_0":
            job_states = {"9_0": "CANCELLED", "8_0": "RUNNING"}
        with monkeypatch.context() as patch:
            patch.setattr(slurm, "job_states", lambda ids, s=job_states: {i: s[i] for i in ids})
            patch.setattr(status.shutil, "which", lambda name: "/usr/bin/" + name)
            (st,), _ = status.store_status(out)
        counted = {"9_0": (2, 0), "8_0": (1, 1)}[live]  # (running, failed)
        assert (st.counts["running"], st.counts["failed"]) == counted, (live, st.counts)


def test_a_group_leaves_a_run_a_one_seed_group_is_training_to_it(
    tiny, reference, tmp_path, monkeypatch
):
    """Group 2 of the tiny suite (seeds 0, 1) with both runs missing, and a live claim on the
    one-seed group of its seed 1 (`vebench run --seeds 1` in another process): the group
    trains seed 0 only and names seed 1's holder; with seed 0 recorded it trains nothing
    ('running elsewhere'); once that claim ends, seed 1 is its to train."""
    import dataclasses
    import shutil

    from vebench import group as groups
    from vebench import runner
    from vebench import suite as suites

    out, g2 = _store_without_group_2(tiny, reference, tmp_path)
    ref, _ = reference
    trained = []

    def fake_train(group, out, tags, on_interval, every, stop_at, work, todo):
        trained.append(todo)
        return groups.Outcome("recorded", [])

    monkeypatch.setattr(groups, "_train_claimed", fake_train)
    one = dataclasses.replace(g2, seeds=g2.seeds[1:])
    key = groups.group_key(g2)
    with locks.claim_group(out, groups.group_key(one)) as claim:
        results.atomic_write(claim.dir / "group.json", json.dumps(groups.describe(one, {})))
        lines: list[str] = []
        summary = runner.run_scale(suites.load(str(tiny)).scale("smoke"), out, lines.append)
        assert trained == [(g2.seeds[0],)] and summary.elsewhere == 1
        host = os.uname().nodename
        who = f"claimed by {host} pid {os.getpid()}"
        assert f"  seed {g2.seeds[1]}: {who} in a group of its own; left to it" in lines
        shutil.copy(ref / "runs" / f"{g2.run_ids()[0]}.json", out / "runs")
        outcome = groups.train_group(g2, out, {})
        assert outcome.state == "running elsewhere" and outcome.holder["pid"] == os.getpid()
        assert trained == [(g2.seeds[0],)]
    assert groups.claimed_elsewhere(out, g2, key) == {}
    groups.train_group(g2, out, {})
    assert trained == [(g2.seeds[0],), (g2.seeds[1],)]


def test_a_group_checks_and_announces_its_runs_under_the_store_lock(
    tiny, reference, tmp_path, monkeypatch
):
    """Two writers that start at once must not both find a run unclaimed: `train_group` reads
    the other claims and writes its group.json while it holds the store lock (here held by
    this test, through a file description of its own), and that group.json lists only the
    runs it will record. Group 2 (seeds 0, 1) beside a live one-seed group of seed 1 announces
    seed 0's run alone; a one-seed group of seed 1 that starts while group 2 trains is then
    free to train seed 1 once the first holder has gone."""
    import dataclasses
    import threading

    from vebench import group as groups

    out, g2 = _store_without_group_2(tiny, reference, tmp_path)
    one = dataclasses.replace(g2, seeds=g2.seeds[1:])
    trained, training, finish = [], threading.Event(), threading.Event()

    def fake_train(group, out, tags, on_interval, every, stop_at, work, todo):
        trained.append((group.seeds, todo, json.loads((work / "group.json").read_text())))
        if group.seeds == g2.seeds:  # group 2 trains until the test lets it finish
            training.set()
            finish.wait(30)
        return groups.Outcome("recorded", [])

    monkeypatch.setattr(groups, "_train_claimed", fake_train)
    with locks.claim_group(out, groups.group_key(one)) as claim:
        results.atomic_write(claim.dir / "group.json", json.dumps(groups.describe(one, {})))
        with locks.store_lock(out):
            writer = threading.Thread(target=groups.train_group, args=(g2, out, {}))
            writer.start()
            assert not training.wait(1.0), "checked the other claims without the store lock"
            assert not (locks.group_dir(out, groups.group_key(g2)) / "group.json").exists()
        assert training.wait(30)
    ((seeds, todo, announced),) = trained
    assert seeds == g2.seeds and todo == (g2.seeds[0],)
    assert announced["run_ids"] == [g2.run_ids()[0]] and announced["seeds"] == list(g2.seeds)
    # Seed 1's first holder has gone; group 2's claim, still live, does not record seed 1.
    assert groups.claimed_elsewhere(out, one, groups.group_key(one)) == {}
    groups.train_group(one, out, {})  # trains at once: group 2 is still in fake_train
    finish.set()
    writer.join(30)
    assert [(s, t) for s, t, _ in trained] == [(g2.seeds, (g2.seeds[0],)), (one.seeds, one.seeds)]


def test_status_reads_the_plan_of_a_packaged_suite_recorded_from_a_removed_checkout(
    tiny, reference, tmp_path, monkeypatch
):
    """Runs recorded with the suite file of a checkout since removed (a worktree's
    suites/tiny.toml): the packaged suite of that name gives the plan, so nothing is 'plan
    unknown'; with no packaged suite of that name the note names the missing file."""
    import shutil

    from vebench import status

    ref, _ = reference
    out = tmp_path / "s"
    shutil.copytree(ref, out)
    gone = "/gone/worktree/suites/tiny.toml"
    for path in (out / "runs").glob("*.json"):
        row = json.loads(path.read_text())
        path.write_text(json.dumps({**row, "suite_source": gone}))
    results.consolidate(out)
    (st,), _ = status.store_status(out)
    assert st.note.startswith("plan unknown") and gone in st.note
    packaged = tmp_path / "packaged"
    packaged.mkdir()
    shutil.copy(tiny, packaged / "tiny.toml")
    monkeypatch.setenv("VEBENCH_SUITES", str(packaged))
    (st,), _ = status.store_status(out)
    assert st.note == "" and st.counts["complete"] == 4 and st.counts["missing"] == 0

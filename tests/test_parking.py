"""`vebench park` / `unpark` on checkpoint folders laid out as orbax lays them out (a step's
folder named by its intervals, complete once it holds _CHECKPOINT_METADATA). A real checkpoint
parked, lost with DIR/.work and resumed: tests/test_runner.py."""

import json

from test_report import add_group
from typer.testing import CliRunner

from vebench import parking
from vebench.cli import app
from vebench.spec import RunSpec


def fake_checkpoint(out, key, step, run_ids, payload=b"state"):
    """DIR/.work/<key>/ with group.json and a complete save of `step` intervals."""
    work = out / ".work" / key
    (work / "checkpoint" / str(step) / "state").mkdir(parents=True)
    (work / "checkpoint" / str(step) / "_CHECKPOINT_METADATA").write_text("{}")
    (work / "checkpoint" / str(step) / "state" / "data").write_bytes(payload)
    (work / "group.json").write_text(
        json.dumps({"label": f"group {key}", "run_ids": run_ids, "seeds": [0], "suite": "s"})
    )
    return work


def steps(folder):
    return sorted(p.name for p in folder.iterdir())


def test_park_copies_the_newest_complete_save_and_only_a_newer_one_replaces_it(tmp_path):
    out = tmp_path / "store"
    work = fake_checkpoint(out, "k1", 3, ["run-a"], b"three")
    (work / "checkpoint" / "4.orbax-checkpoint-tmp-17").mkdir()  # a save cut off: not copied
    parked, removed = parking.park(out)
    assert [(p.key, p.label, p.intervals) for p in parked] == [("k1", "group k1", 3)]
    assert removed == []
    target = out / "checkpoints" / "k1"
    assert steps(target / "checkpoint") == ["3"]
    assert (target / "checkpoint" / "3" / "state" / "data").read_bytes() == b"three"
    record = json.loads((target / "parked.json").read_text())
    assert (record["label"], record["run_ids"], record["intervals"]) == ("group k1", ["run-a"], 3)
    assert parking.park(out) == ([], [])  # nothing newer
    (work / "checkpoint" / "5" / "state").mkdir(parents=True)
    (work / "checkpoint" / "5" / "_CHECKPOINT_METADATA").write_text("{}")
    (work / "checkpoint" / "5" / "state" / "data").write_bytes(b"five")
    assert [p.intervals for p in parking.park(out)[0]] == [5]
    assert steps(target / "checkpoint") == ["5"]
    assert not [p for p in (out / "checkpoints").iterdir() if p.name.startswith(".")]


def test_unpark_restores_a_lost_work_folder_and_never_overwrites_a_newer_checkpoint(tmp_path):
    out = tmp_path / "store"
    work = fake_checkpoint(out, "k1", 3, ["run-a"], b"three")
    parking.park(out)
    for p in sorted(work.rglob("*"), reverse=True):  # the clone has no DIR/.work
        p.rmdir() if p.is_dir() else p.unlink()
    work.rmdir()
    restored = parking.unpark(out)
    assert [(p.key, p.intervals) for p in restored] == [("k1", 3)]
    assert (work / "checkpoint" / "3" / "state" / "data").read_bytes() == b"three"
    assert parking.unpark(out) == []  # the local one is as new
    (work / "checkpoint" / "6").mkdir()
    (work / "checkpoint" / "6" / "_CHECKPOINT_METADATA").write_text("{}")
    assert parking.unpark_group(out, "k1") == 0
    assert steps(work / "checkpoint") == ["3", "6"]  # untouched


def test_a_recorded_groups_parked_checkpoint_is_removed_and_status_lists_the_rest(tmp_path):
    out = tmp_path / "store"
    add_group(out, RunSpec(env="inverted_pendulum"), lambda s: 100.0, seeds=[0])
    (recorded,) = [p.stem for p in (out / "runs").glob("*.json")]
    fake_checkpoint(out, "done", 2, [recorded])
    fake_checkpoint(out, "open", 2, ["not-recorded"])
    assert [p.key for p in parking.park(out)[0]] == ["open"]  # a recorded group is not parked
    (out / "checkpoints" / "done").mkdir()  # parked before its runs were recorded
    (out / "checkpoints" / "done" / "parked.json").write_text(
        json.dumps({"label": "group done", "run_ids": [recorded]})
    )
    assert parking.prune(out) == ["group done"]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["open"]
    status = CliRunner().invoke(app, ["status", str(out)])
    assert status.exit_code == 0, status.output
    assert "  parked: group open (seeds 0): checkpoint after interval 2, parked " in status.output
    assert "group done" not in status.output


def test_park_and_unpark_of_a_missing_store_exit_2_and_write_nothing(tmp_path):
    for command in ("park", "unpark"):
        result = CliRunner().invoke(app, [command, str(tmp_path / "nope")])
        assert result.exit_code == 2
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert len(lines) == 1 and f"{str(tmp_path / 'nope')!r} does not exist" in lines[0]
    assert not (tmp_path / "nope").exists()

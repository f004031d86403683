"""Bad input: exit status 2, one line naming the bad value and what is allowed, nothing written."""

import pytest
from typer.testing import CliRunner

from vebench.cli import app

BAD_INPUTS = [
    (["--steps", "1000000000000"], "steps must be at most 2,147,483,647"),
    (
        [
            "--expansion",
            "critic",
            "--model",
            "oracle",
            "--horizon",
            "2",
            "--particles",
            "1000000000",
        ],
        "particles must be at most 100,000",
    ),
    (
        [
            "--env",
            "hopper",
            "--expansion",
            "critic",
            "--model",
            "oracle",
            "--horizon",
            "30",
            "--particles",
            "100000",
        ],
        "GiB for the targets",
    ),
    (["--env", "point_mass", "--steps", "300", "--evals", "100"], "evals (100) more than the 44"),
    (["--env", "hopper", "--steps", "1000000"], "steps (1,000,000) must be a multiple of num_envs"),
    (["--env", "pong"], "unknown environment 'pong'; allowed: inverted_pendulum"),
    (["--agent", "ppo"], "unknown agent 'ppo'; allowed: sac, ddpg"),
    (["--expansion", "critic", "--model", "perfect"], "unknown model 'perfect'; allowed"),
    (
        ["--expansion", "critic", "--model", "oracle", "--horizon", "-1"],
        "horizon must be >= 0, got -1",
    ),
    (
        ["--expansion", "critic", "--model", "oracle", "--particles", "0"],
        "particles must be >= 1, got 0",
    ),
    (["--steps", "0"], "steps must be a positive integer, got 0"),
    (["--steps", "-5"], "steps must be a positive integer, got -5"),
    (
        ["--expansion", "retrace", "--model", "oracle", "--horizon", "3"],
        "expansion 'retrace' uses no model, got model 'oracle'; allowed: none",
    ),
    (["--expansion", "critic", "--horizon", "3"], "expansion 'critic' needs a model"),
    (["--horizon", "3"], "expansion 'none' needs horizon 0"),
    (["--seeds", "a,b"], "bad seeds 'a,b'"),
    (["--seeds", "1,1"], "bad seeds '1,1'"),
    (
        ["--backend", "mjx"],
        "backend 'mjx' is not available for inverted_pendulum (variant paper); allowed: analytic",
    ),
    (["--env", "hopper", "--backend", "mjx"], "allowed: generalized, positional, spring"),
    (
        [
            "--env",
            "hopper",
            "--expansion",
            "critic",
            "--model",
            "oracle",
            "--horizon",
            "2",
            "--backend",
            "spring",
        ],
        "the oracle needs backend 'generalized'",
    ),
    (["--variant", "gym"], "unknown variant 'gym'; allowed: paper, brax"),
    (["--model-schedule", "fast"], "unknown model_schedule 'fast'; allowed: paper, cpu"),
]


@pytest.mark.parametrize("args,message", BAD_INPUTS)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "results"
    result = CliRunner().invoke(
        app, ["train", *args, "--out", str(out), "--cache-dir", str(tmp_path / "cache")]
    )
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], result.output
    assert not out.exists() and not (tmp_path / "cache").exists()


def test_out_must_not_be_a_file(tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("keep me")
    result = CliRunner().invoke(app, ["train", "--out", str(target), "--cache-dir", ""])
    assert result.exit_code == 2 and "is a file" in result.output
    assert target.read_text() == "keep me"

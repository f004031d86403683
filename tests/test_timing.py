"""Controlled timing (`vebench time`, `vebench.timing`): the workload counted by hand, the
estimate's sum, a real measurement of the tiny suite, and bad input."""

import dataclasses

import pandas as pd
import pytest
from test_train import TINY
from typer.testing import CliRunner

from vebench import timing
from vebench.cli import app
from vebench.spec import RunSpec

# The point mass of the training tests, with CE on the learned model: 600 steps, one
# environment, 256 prefill steps, 2 evaluations, model minibatches of 256.
TINY_CE_LEARNED = {**TINY, "expansion": "critic", "model": "learned", "horizon": 2}


def _spec(**changes):
    return RunSpec(**{**TINY_CE_LEARNED, **changes}).resolve()


def test_workload_counts_the_runs_parts_by_hand():
    # 600 steps - 256 prefill = 344 training collection steps over 2 evaluations.
    # Paper schedule, one epoch after each step i = 1..344 on a replay of 256 + i transitions:
    # floor((256 + i) / 256) = 1 for i = 1..255 (255 minibatches), 2 for i = 256..344 (89 x 2
    # = 178): 433 after the pre-training.
    assert timing.workload(_spec(model_schedule="paper")) == timing.Workload(344, 433, 2, 0)
    # cpu schedule, 1/20 epoch: floor((256 + i) / 5120) = 0, so its minimum of 1 per step: 344.
    assert timing.workload(_spec(model_schedule="cpu")) == timing.Workload(344, 344, 2, 0)
    # Retrace trains no model; a target-variance run analyses its targets at every evaluation.
    assert timing.workload(_spec(expansion="retrace", model="none")) == timing.Workload(
        344, 0, 2, 0
    )
    # At H = 0 the learned model is not fitted (`RunPrograms.fits_model`): AE with P = 2.
    ae0 = _spec(expansion="actor", horizon=0, particles=2)
    assert timing.workload(ae0) == timing.Workload(344, 0, 2, 0)
    tv = _spec(expansion="none", model="none", horizon=0, tv_horizons=(0, 1))
    assert timing.workload(tv) == timing.Workload(344, 0, 2, 2)


def test_train_seconds_is_the_sum_of_the_parts():
    costs = timing.PartCosts(
        prefill_s=1.5, iteration_s=0.01, minibatch_s=0.07, evaluate_s=0.2, analysis_s=0.5
    )
    # 1.5 + 344 x 0.01 + 433 x 0.07 + 2 x 0.2 + 2 x 0.5 = 1.5 + 3.44 + 30.31 + 0.4 + 1.0
    assert timing.train_seconds(timing.Workload(344, 433, 2, 2), costs) == pytest.approx(36.65)
    assert timing.train_seconds(timing.Workload(344, 0, 2, 0), costs) == pytest.approx(5.34)
    # One minibatch fitted inside each timed iteration (in its 0.01 s): 344 of the 433 are
    # there, the other 89 at 0.07 s: 1.5 + 3.44 + 6.23 + 0.4 + 1.0.
    inside = dataclasses.replace(costs, iteration_minibatches=1.0)
    assert timing.train_seconds(timing.Workload(344, 433, 2, 2), inside) == pytest.approx(12.57)
    # More inside the iterations than the run fits (never negative): the iterations alone.
    more = dataclasses.replace(costs, iteration_minibatches=2.0)
    assert timing.train_seconds(timing.Workload(344, 433, 2, 0), more) == pytest.approx(5.34)
    # An interval call's fixed cost, 0.25 s, once per interval (2 evaluations): + 0.5.
    fixed = dataclasses.replace(costs, interval_fixed_s=0.25)
    assert timing.train_seconds(timing.Workload(344, 0, 2, 0), fixed) == pytest.approx(5.84)


def test_a_timed_iteration_fits_the_model_as_the_run_does(monkeypatch):
    """CE on the learned model, paper schedule: from the prefilled replay of 256 transitions
    a step fits floor((256 + i) / 256) = 1 minibatch for i < 256, so a timed burst of fewer
    iterations fits one per iteration, inside `iteration_s`; the estimate adds the other
    433 - 344 = 89 at `minibatch_s`. A burst past the 255th iteration counts the second
    minibatch of each later step: 300 iterations fit 255 + 45 x 2 = 345, 1.15 per iteration."""
    from vebench.suite import SeedGroup

    spec = _spec(model_schedule="paper")
    # A burst's size follows the host's speed (CI once ran 292 iterations in 0.2 s), so the
    # bursts are capped at 200 iterations to stay in the one-minibatch range on any host.
    # Bursts of 0.2 s, the median of 3 rounds: an interval call's fixed cost is about 0.03 s,
    # and with one round of 0.05 s bursts a loaded host (two training writers beside the test)
    # once timed the call at no iterations slower than the burst (an iteration cost of 0).
    monkeypatch.setattr(timing, "MAX_UNITS", 200)
    group = SeedGroup(spec, (0,), "ce learned")
    (timer,) = timing.measure([group], echo=lambda _: None, rounds=3, burst_s=0.2, load=lambda: 0.0)
    assert 1 <= timer.units["interval"] <= 200
    assert timer.iteration_minibatches == 1.0
    assert timer.fitted_per_iteration(300) == pytest.approx(1.15)
    c = timer.costs()
    assert c.iteration_minibatches == 1.0 and c.minibatch_s > 0 and c.iteration_s > 0
    assert c.interval_fixed_s > 0  # the call at no iterations: diagnostics, the state's copy
    by_hand = c.prefill_s + 344 * c.iteration_s + 89 * c.minibatch_s
    by_hand += 2 * (c.interval_fixed_s + c.evaluate_s)
    assert timing.train_seconds(timer.work, c) == pytest.approx(by_hand)


def test_config_id_names_the_configuration_not_the_seeds():
    a, b = _spec(), _spec(horizon=3)
    assert timing.config_id(a) == timing.config_id(dataclasses.replace(a))
    assert timing.config_id(a) != timing.config_id(b)


def test_time_measures_every_group_and_writes_its_rows(tiny, tmp_path):
    out = tmp_path / "store"
    args = ["time", str(tiny), "--scale", "smoke", "--out", str(out)]
    args += ["--rounds", "2", "--burst", "0.05", "--cache-dir", str(tmp_path / "cache")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    files = list((out / "timings").glob("tiny-smoke-*.csv"))
    assert len(files) == 1
    rows = pd.read_csv(files[0])
    assert list(rows.label) == ["sac H=0 P=1 on point_mass", "sac-retrace H=2 P=1 on point_mass"]
    assert (rows.rounds == 2).all() and (rows.program_seeds == "0,1").all()
    assert (rows.iterations == 344).all() and (rows.model_minibatches == 0).all()
    assert (rows[["prefill_s", "iteration_s", "evaluate_s", "interval_fixed_s"]] > 0).all().all()
    by_hand = rows.prefill_s + rows.iterations * rows.iteration_s
    by_hand += rows.evals * (rows.interval_fixed_s + rows.evaluate_s)
    assert rows.train_s.to_numpy() == pytest.approx(by_hand.to_numpy())
    assert rows.config_id.is_unique and (rows.suite == "tiny").all()
    assert rows.git_commit.notna().all() and rows.device.str.startswith("cpu").all()
    assert (rows.estimator == timing.ESTIMATOR).all()
    assert (rows.host_gflops > 0).all() and (rows.host_cpu.str.len() > 0).all()
    read = timing.read_timings(tmp_path)
    assert len(read) == 2 and set(read.timings_file) == {str(files[0])}
    assert "sac-retrace H=2 P=1 on point_mass | 2 |" in result.output


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--rounds", "0"], "bad --rounds 0; allowed: an integer from 1 to 100"),
        (["--burst", "0"], "bad --burst 0.0; allowed: seconds from 0.05 to 600"),
        (["--only", "horizon=7"], "--only horizon=7: no seed group"),
        (["--seeds", "3-1"], "--seeds: bad seeds '3-1'"),
    ],
)
def test_time_bad_input_exits_2_and_writes_nothing(tiny, tmp_path, extra, message):
    out = tmp_path / "store"
    args = ["time", str(tiny), "--scale", "smoke", "--out", str(out), *extra]
    result = CliRunner().invoke(app, [*args, "--cache-dir", str(tmp_path / "cache")])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], result.output
    assert not out.exists() and not (tmp_path / "cache").exists()


def test_a_plan_past_the_memory_map_limit_is_refused_before_it_aborts():
    """The process held 1,000 maps; the first group took 2,500 more: 31 groups project to
    3,500 + 30 x 2,500 = 78,500, past 0.9 x 65,530 = 58,977, so it stops, saying that at most
    floor((58,977 - 1,000) / 2,500) = 23 groups fit; with the limit at 262,144 they fit."""
    with pytest.raises(timing.MapLimitError) as caught:
        timing.check_map_budget(1_000, 3_500, 65_530, 1, 31)
    message = str(caught.value)
    assert "the 31 seed groups would need about 78,500 memory maps" in message
    assert "(2,500 per group, measured on 1)" in message and "at most 23 groups" in message
    assert "sysctl -w vm.max_map_count=262120" in message
    timing.check_map_budget(1_000, 3_500, 262_144, 1, 31)
    # After 10 groups at 2,000 each, 21 more project to 21,000 + 21 x 2,000 = 63,000: refused.
    with pytest.raises(timing.MapLimitError):
        timing.check_map_budget(1_000, 21_000, 65_530, 10, 31)
    counted = timing.memory_maps()  # Linux: this process's maps and the kernel's limit
    assert counted is None or (counted[0] > 0 and counted[1] > 0)


def test_time_past_the_map_limit_exits_2_and_writes_nothing(tiny, tmp_path, monkeypatch):
    """A kernel whose limit the first group's programs already pass: one line, exit 2, no
    timings file (the rounds, which write, never start)."""
    counts = iter([(1_000, 3_000), (2_900, 3_000)])
    monkeypatch.setattr(timing, "memory_maps", lambda: next(counts))
    out = tmp_path / "store"
    args = ["time", str(tiny), "--scale", "smoke", "--out", str(out), "--rounds", "1"]
    args += ["--burst", "0.05", "--cache-dir", str(tmp_path / "cache")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("vebench: error")]
    assert len(errors) == 1 and "vm.max_map_count is 3,000" in errors[0], result.output
    assert not list(out.glob("timings/*.csv"))

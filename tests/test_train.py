"""The training program: every agent/expansion/model runs, seeds are vmapped, runs are
repeatable, divergence is caught per seed, and results are recorded. Uses the cheap point mass."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny_suite import INTERVAL_METRICS

from vebench import results
from vebench.experiment import train_and_record
from vebench.spec import RunSpec
from vebench.train import expected_interval_s, is_host_measurement, make_train

TINY = dict(
    env="point_mass",
    steps=600,
    min_replay=256,
    batch_size=32,
    evals=2,
    eval_episodes=4,
    hidden=(32, 32),
    model_hidden=(32, 32),
    model_schedule="cpu",
    profile_phases=False,
)


@pytest.fixture(scope="module")
def sac_trainer():
    return make_train(RunSpec(**TINY))


def test_metrics_shapes_and_budget(sac_trainer):
    res = sac_trainer.train([0, 1])
    for name in sorted(INTERVAL_METRICS | {"model_error_h"}):
        assert res.metrics[name].shape == (2, 2), name
    steps = res.metrics["env_steps"]
    assert steps[-1, 0] == 600  # the budget, exactly
    assert np.all(np.isfinite(res.metrics["critic_loss"]))
    assert np.all(res.metrics["host_gflops"] > 0)
    assert not np.allclose(res.metrics["critic_loss"][:, 0], res.metrics["critic_loss"][:, 1])
    assert res.compile_s > 0 and res.phase_s["train"] > 0


def test_phase_split_sums_to_interval_time():
    res = make_train(
        RunSpec(
            **{
                **TINY,
                "profile_phases": True,
                "expansion": "critic",
                "model": "learned",
                "horizon": 1,
            }
        )
    ).train([0])
    m = res.metrics
    total = m["time_collect_s"] + m["time_model_s"] + m["time_update_s"]
    np.testing.assert_allclose(total, m["time_train_s"], rtol=1e-6)
    # Every phase got a share (which is larger is a timing, and a loaded CPU can flip it: that
    # comparison belongs to `make bench`, not to a test).
    assert all(np.all(m[f"time_{p}_s"] > 0) for p in ("collect", "model", "update"))
    assert set(res.phase_s) >= {"prefill", "train", "evaluate", "collect", "model_fit", "update"}


def test_same_seed_same_numbers(sac_trainer):
    a = sac_trainer.train([0, 1])
    b = sac_trainer.train([0, 1])  # reuses the compiled programs
    assert b.compile_s == 0.0
    for k in ("eval_return", "critic_loss", "actor_grad_std"):
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])


@pytest.mark.parametrize(
    "kw",
    [
        dict(expansion="retrace", horizon=3),
        dict(expansion="critic", model="oracle", horizon=3, particles=2),
        dict(expansion="critic", model="learned", horizon=2),
        dict(expansion="actor", model="oracle", horizon=3),
        dict(expansion="actor", model="learned", horizon=2, particles=2),
        dict(agent="ddpg", expansion="retrace", horizon=2),
        dict(agent="ddpg", expansion="actor", model="oracle", horizon=2),
    ],
    ids=lambda kw: "-".join(str(v) for v in kw.values()),
)
def test_every_method_trains_finitely(kw):
    res = make_train(RunSpec(**{**TINY, **kw})).train([0])
    m = res.metrics
    assert np.all(np.isfinite(m["critic_loss"])) and np.all(np.isfinite(m["actor_loss"]))
    assert m["diverged"][-1, 0] == 0
    assert abs(m["actor_grad_std"][-1, 0]) > 0 and abs(m["critic_grad_std"][-1, 0]) > 0
    if kw.get("model") == "learned":
        assert np.isfinite(m["model_error"][-1, 0]) and np.isfinite(m["model_error_h"][-1, 0])
        assert m["model_error_h"][-1, 0] >= 0
    if kw.get("agent") == "ddpg":
        assert m["alpha"][-1, 0] == 0 and m["entropy"][-1, 0] == 0


def test_divergence_is_caught_and_recorded(tmp_path):
    spec = RunSpec(**{**TINY, "critic_lr": 1e12, "actor_lr": 1e12})
    rows = train_and_record(spec, [0], tmp_path)
    assert rows[0]["status"] == "diverged" and rows[0]["diverged_at_step"] > 0
    metrics = results.load_metrics(tmp_path)
    diverged = metrics[metrics.metric == "diverged"].value.to_numpy()
    assert diverged[-1] == 1.0
    assert metrics.env_step.max() == rows[0]["diverged_at_step"]  # the record stops there


def test_train_and_record_writes_tidy_tables(tmp_path, sac_trainer):
    rows = train_and_record(sac_trainer.spec, [0, 1], tmp_path)
    runs = results.read_table(tmp_path / "runs.csv")
    metrics = results.read_table(tmp_path / "metrics.csv")
    assert sorted(runs.run_id) == sorted(r["run_id"] for r in rows)
    assert set(runs.status) == {"complete"}
    # The first update comes after the prefill, before the end of the run.
    assert (runs.first_update_s > runs.prefill_s).all() and (
        runs.first_update_s < runs.wall_s
    ).all()
    for col in (
        "git_commit",
        "versions",
        "device",
        "compile_s",
        "train_s",
        "evaluate_s",
        "backend",
        "horizon",
        "seed",
    ):
        assert col in runs.columns, col
    assert list(metrics.columns) == ["run_id", "env_step", "metric", "value"]
    assert set(metrics.run_id) == set(runs.run_id)
    assert metrics.groupby("run_id").metric.nunique().min() >= 13


def test_a_failing_run_is_recorded_as_failed(tmp_path, monkeypatch):
    import vebench.experiment as experiment

    def boom(spec):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(experiment, "make_train", boom)
    rows = train_and_record(RunSpec(**TINY), [3], tmp_path)
    assert rows[0]["status"] == "failed" and "simulated failure" in rows[0]["error"]
    assert results.load_runs(tmp_path).status.tolist() == ["failed"]


def test_critic_loss_is_half_the_mean_over_heads_and_batch():
    from vebench.agents.actor_critic import critic_regression_loss

    q = jnp.array([[1.0, 2.0], [3.0, 4.0]])  # heads x batch
    target = jnp.array([0.0, 1.0])
    # errors 1, 1, 3, 3 -> squares 1, 1, 9, 9 -> mean 5 -> 0.5 * 5
    assert float(critic_regression_loss(q, target)) == 2.5


def test_paper_model_schedule_minibatch_count_equals_the_formula():
    """200 epochs of pre-training, then floor(N / 256) minibatches after every collection step
    (N: transitions in the replay), as the authors' `network_model.train`."""
    spec = RunSpec(
        **{
            **TINY,
            "expansion": "critic",
            "model": "learned",
            "horizon": 1,
            "model_schedule": "paper",
        }
    ).resolve()
    trainer = make_train(spec)
    res = trainer.train([0])
    prefill = math.ceil(spec.min_replay / spec.num_envs)  # 256 rows
    expected, rows = (prefill * spec.num_envs * 200) // 256, prefill
    counts = []
    assert sum(trainer.interval_iters) * spec.num_envs == spec.steps - spec.min_replay
    for iterations in trainer.interval_iters:
        for _ in range(iterations):
            rows = min(rows + 1, trainer.replay_rows)
            expected += (rows * spec.num_envs) // 256
        counts.append(expected)
    assert res.metrics["model_minibatches"][:, 0].tolist() == counts


def test_a_diverged_seed_stops_while_its_sibling_completes(tmp_path, monkeypatch):
    """Seed 1's critic is made non-finite after the prefill: it diverges at its first update,
    its record ends there; seed 0 in the same vmapped program trains to the end."""
    import vebench.experiment as experiment

    trainer = make_train(RunSpec(**TINY))
    prefill = trainer._program("prefill")

    def poison_second_seed(state):
        state = prefill(state)
        critic = jax.tree.map(lambda x: x.at[1].set(jnp.nan), state.agent.critic)
        return state.replace(agent=state.agent.replace(critic=critic))

    trainer._programs["prefill"] = jax.jit(poison_second_seed)
    monkeypatch.setattr(experiment, "make_train", lambda spec: trainer)
    rows = train_and_record(trainer.spec, [0, 1], tmp_path)
    assert [r["status"] for r in rows] == ["complete", "diverged"]
    first_update = (trainer.prefill_iters + 1) * trainer.spec.num_envs  # after one collection
    assert rows[1]["diverged_at_step"] == first_update and rows[0]["diverged_at_step"] is None
    metrics = results.load_metrics(tmp_path)
    sibling, stopped = (metrics[metrics.run_id == r["run_id"]] for r in rows)
    assert sibling.env_step.max() == rows[0]["env_steps"] >= 600
    assert set(stopped.env_step) == {first_update}
    assert set(stopped.metric) == {"eval_return", "diverged"}
    assert np.isfinite(stopped[stopped.metric == "eval_return"].value).all()


def test_a_run_resumed_from_its_checkpoint_equals_an_uninterrupted_run(tmp_path):
    """Critic expansion on the learned model (the ensemble's state is part of the checkpoint):
    stopped after interval 2 of 4 (the checkpoint of interval 2 saved) and resumed from the
    checkpoint on disk, its metrics and final state equal an uninterrupted run's bit for bit
    (wall times aside); a checkpoint of another computation (fingerprint) is deleted, not
    resumed. One trainer serves the three runs (its programs compile once)."""
    from vebench.checkpoint import TrainCheckpoint

    spec = RunSpec(**{**TINY, "evals": 4, "expansion": "critic", "model": "learned", "horizon": 2})
    trainer = make_train(spec)
    full = trainer.train([0, 1])

    class Stop(Exception):
        pass

    def stop_at_third(i, row):
        if i == 2:
            raise Stop

    ckpt = TrainCheckpoint(tmp_path / "ckpt", every=1, fingerprint="group-a")
    with pytest.raises(Stop):
        trainer.train([0, 1], stop_at_third, ckpt)
    assert ckpt.saved_at == 2
    resumed = trainer.train([0, 1], None, TrainCheckpoint(tmp_path / "ckpt", 0, "group-a"))
    assert resumed.resumed_from == 2
    assert set(resumed.metrics) == set(full.metrics)
    for name, values in full.metrics.items():
        if not is_host_measurement(name):
            np.testing.assert_array_equal(resumed.metrics[name], values, err_msg=name)
    leaves = zip(
        jax.tree.leaves(resumed.final_state), jax.tree.leaves(full.final_state), strict=True
    )
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in leaves)
    other = TrainCheckpoint(tmp_path / "ckpt", 0, "group-b")
    assert other.restore(jax.eval_shape(lambda: full.final_state)) is None
    assert not (tmp_path / "ckpt").exists()  # another computation's state is deleted


def test_the_expected_interval_scales_training_by_iterations_and_adds_the_fixed_phases():
    """Interval 3 of 75 iterations after one of 50 that trained 100 s and evaluated 10 s:
    100 * 75 / 50 + 10 = 160 s; with a 5 s target-variance analysis, 165 s."""
    last = {"time_train_s": np.array([100.0, 100.0]), "time_eval_s": np.array([10.0, 10.0])}
    assert expected_interval_s(last, 50, 75) == pytest.approx(160.0)
    assert expected_interval_s({**last, "time_tv_s": np.array([5.0, 5.0])}, 50, 75) == 165.0


def test_a_stop_time_saves_the_last_interval_and_stops_before_the_next(
    tmp_path, sac_trainer, monkeypatch
):
    """A stop time reached at the end of interval 1 (the checkpoint's clock set to it): the
    training saves interval 1 and raises `StoppedForTime` before interval 2, with interval 2's
    expected length; resumed without a stop time it trains interval 2 alone and equals an
    uninterrupted run bit for bit (wall times aside). The first interval starts whatever the
    clock says: it has no interval before it to go by."""
    from vebench import checkpoint

    full = sac_trainer.train([0, 1])
    seen: dict[int, dict] = {}
    ckpt = checkpoint.TrainCheckpoint(tmp_path / "ckpt", 0, "group", stop_at=1000.0)
    monkeypatch.setattr(checkpoint, "_now", lambda: 1000.0)
    with pytest.raises(checkpoint.StoppedForTime) as stop:
        sac_trainer.train([0, 1], lambda i, row: seen.setdefault(i, row), ckpt)
    assert list(seen) == [0]
    iters = sac_trainer.interval_iters
    assert (stop.value.done, stop.value.left_s) == (1, 0.0)
    assert stop.value.expected_s == expected_interval_s(seen[0], iters[0], iters[1])
    assert checkpoint.saved_intervals(tmp_path / "ckpt") == 1
    resumed = sac_trainer.train(
        [0, 1], None, checkpoint.TrainCheckpoint(tmp_path / "ckpt", 0, "group")
    )
    assert resumed.resumed_from == 1
    for name, values in full.metrics.items():
        if not is_host_measurement(name):
            np.testing.assert_array_equal(resumed.metrics[name], values, err_msg=name)


def test_at_h0_the_learned_model_is_not_fitted_and_the_agent_is_unchanged():
    """AE with 2 particles at H = 0 never rolls its model: the run fits none (no minibatches,
    the model's parameters as initialised, no model error), and its agent's numbers equal
    those of the same run made to fit the model, bit for bit (the key advances as a fit's)."""
    spec = RunSpec(**{**TINY, "expansion": "actor", "model": "learned", "particles": 2})
    lean, fitting = make_train(spec), make_train(spec)
    assert not lean.programs.fits_model
    fitting.programs.fits_model = True
    a, b = lean.train([0]), fitting.train([0])
    assert a.metrics["model_minibatches"][-1, 0] == 0 and b.metrics["model_minibatches"][-1, 0] > 0
    assert np.isnan(a.metrics["model_error"]).all() and np.isfinite(b.metrics["model_error"]).all()
    init = lean.programs.init(jax.random.PRNGKey(0)).model
    same = jax.tree.map(lambda x, y: bool((x[0] == y).all()), a.final_state.model, init)
    assert all(jax.tree.leaves(same))
    for name in ("eval_return", "critic_loss", "actor_loss", "alpha"):
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name], err_msg=name)

"""The target-distribution analysis (suite target-variance): the Wasserstein distance against
scipy and by hand, the H-step and Monte-Carlo particles on a deterministic system worked by hand,
variance that grows linearly with H on a random walk, and the statistics recorded by a run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from vebench.envs import Transition
from vebench.spec import RunSpec, SpecError
from vebench.target_analysis import target_statistics, wasserstein_1d
from vebench.train import make_train


def test_wasserstein_by_hand_and_against_scipy():
    x, y = jnp.array([[0.0], [1.0]]), jnp.array([[3.0], [1.0]])
    assert float(wasserstein_1d(x, y)[0]) == pytest.approx((1 + 2) / 2)  # sorted: 0-1, 1-3
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 4)), rng.normal(1.0, 2.0, size=(50, 4))
    ours = np.asarray(wasserstein_1d(jnp.asarray(a), jnp.asarray(b)))
    assert ours == pytest.approx(
        [stats.wasserstein_distance(a[:, j], b[:, j]) for j in range(4)], rel=1e-5
    )


class ConstantRewardModel:
    """Never terminates; reward 1 each step, or the action itself (`reward_is_action`)."""

    def __init__(self, reward_is_action=False):
        self.reward_is_action = reward_is_action

    def start(self, params, obs, q, qd):
        return obs

    def step(self, params, carry, action, key):
        reward = action[:, 0] if self.reward_is_action else jnp.ones(carry.shape[0])
        return carry, carry, reward, jnp.zeros(carry.shape[0], bool)


def batch(n, reward=2.0):
    obs = jnp.zeros((n, 1))
    return Transition(
        obs=obs,
        action=jnp.zeros((n, 1)),
        reward=jnp.full(n, reward),
        next_obs=obs,
        terminated=jnp.zeros(n, bool),
        truncated=jnp.zeros(n, bool),
        q=obs,
        qd=obs,
        next_q=obs,
        next_qd=obs,
        behaviour_logp=jnp.zeros(n),
    )


def test_deterministic_targets_by_hand():
    """gamma = 0.5, r = 2, model reward 1, Q = 4, alpha = 0 (no entropy terms):
    Q^0 = 2 + 0.5 * 4 = 4; Q^2 = 2 + 0.5 (1 + 0.5) + 0.5^3 * 4 = 3.25;
    Monte-Carlo over 3 steps = 2 + 0.5 (1 + 0.5 + 0.25) = 2.875. No spread: variance 0."""
    act = lambda obs, key: (jnp.zeros((obs.shape[0], 1)), jnp.zeros(obs.shape[0]))  # noqa
    q = lambda obs, action: jnp.full(obs.shape[0], 4.0)  # noqa
    out = target_statistics(
        ConstantRewardModel(), act, q, batch(3), 0.0, 0.5, (0, 2), 4, 3, jax.random.PRNGKey(0)
    )
    assert float(out["mc_mean"]) == pytest.approx(2.875)
    assert float(out["target_mean_h0"]) == pytest.approx(4.0)
    assert float(out["target_mean_h2"]) == pytest.approx(3.25)
    assert float(out["wasserstein_h0"]) == pytest.approx(1.125)
    assert float(out["wasserstein_h2"]) == pytest.approx(0.375)
    assert float(out["target_var_h2"]) == pytest.approx(0.0) == float(out["mc_var"])


def test_variance_grows_linearly_with_h_on_a_random_walk():
    """Reward = action ~ N(0, 1) i.i.d., gamma = 1, Q = 0: Q^H is r plus a sum of H standard
    normals, so its variance is H (and its mean r)."""
    act = lambda obs, key: (jax.random.normal(key, (obs.shape[0], 1)), jnp.zeros(obs.shape[0]))  # noqa
    q = lambda obs, action: jnp.zeros(obs.shape[0])  # noqa
    out = target_statistics(
        ConstantRewardModel(reward_is_action=True),
        act,
        q,
        batch(64),
        0.0,
        1.0,
        (0, 1, 4, 9),
        400,
        16,
        jax.random.PRNGKey(1),
    )
    for h in (0, 1, 4, 9):
        assert float(out[f"target_var_h{h}"]) == pytest.approx(h, abs=0.1 * h + 1e-6)
        assert float(out[f"target_mean_h{h}"]) == pytest.approx(2.0, abs=0.1)
    assert float(out["mc_var"]) == pytest.approx(16, rel=0.1)


def test_bad_analysis_settings_are_refused():
    with pytest.raises(SpecError, match="tv_horizons must be distinct horizons >= 0"):
        RunSpec(tv_horizons=(0, -1)).resolve()
    with pytest.raises(SpecError, match="tv_particles must be >= 2"):
        RunSpec(tv_horizons=(0, 1), tv_particles=1).resolve()
    with pytest.raises(SpecError, match="the target analysis rolls out the oracle"):
        RunSpec(env="hopper", backend="spring", tv_horizons=(0,)).resolve()


def test_a_run_records_the_statistics_at_every_evaluation():
    spec = RunSpec(
        env="point_mass",
        steps=600,
        min_replay=256,
        batch_size=32,
        evals=2,
        eval_episodes=4,
        hidden=(32, 32),
        profile_phases=False,
        tv_horizons=(0, 5),
        tv_particles=8,
        tv_samples=16,
        tv_mc_steps=40,
    ).resolve()
    result = make_train(spec).train([0, 1])
    for name in ("tv_wasserstein_h0", "tv_target_mean_h5", "tv_target_var_h5", "tv_mc_var"):
        assert result.metrics[name].shape == (2, 2) and np.isfinite(result.metrics[name]).all()
    # The policy is stochastic: five sampled steps spread the targets more than one action.
    assert (result.metrics["tv_target_var_h5"] > result.metrics["tv_target_var_h0"]).all()
    assert result.phase_s["target_variance"] > 0


def test_chunked_particles_equal_vmapped_ones():
    """Rolling particles out a few at a time (bounded memory) changes nothing but memory."""
    from vebench.expansion import critic_expansion_particles

    act = lambda obs, key: (jax.random.normal(key, (obs.shape[0], 1)), jnp.zeros(obs.shape[0]))  # noqa
    q = lambda obs, action: action[:, 0]  # noqa
    args = (
        ConstantRewardModel(reward_is_action=True),
        None,
        act,
        q,
        batch(5),
        0.0,
        0.9,
        3,
        8,
        jax.random.PRNGKey(2),
    )
    whole = critic_expansion_particles(*args)
    chunked = critic_expansion_particles(*args, chunk=3)  # 3 + 3 + 2
    assert whole.shape == chunked.shape == (8, 5)
    np.testing.assert_allclose(np.asarray(chunked), np.asarray(whole), rtol=1e-6)

"""The learned ensemble fits a known system; the oracle is differentiable; rollouts mask."""

import jax
import jax.numpy as jnp
import numpy as np

from vebench.dynamics import LearnedDynamics, OracleDynamics
from vebench.ensemble import Ensemble
from vebench.envs import make_env
from vebench.expansion import rollout


def _linear_system(key, n):
    """s' = s + 0.1 * [s1, -s0] + 0.05 a,  r = -s0^2 (exactly known, noise-free)."""
    k1, k2 = jax.random.split(key)
    s = jax.random.uniform(k1, (n, 2), minval=-1, maxval=1)
    a = jax.random.uniform(k2, (n, 1), minval=-1, maxval=1)
    nxt = s + 0.1 * jnp.stack([s[:, 1], -s[:, 0]], -1) + 0.05 * a
    return s, a, nxt, -(s[:, 0] ** 2)


def test_ensemble_fits_a_known_system():
    ens = Ensemble(2, 1, members=5, hidden=(64, 64), learning_rate=3e-3)
    state = ens.init(jax.random.PRNGKey(0))
    s, a, nxt, r = _linear_system(jax.random.PRNGKey(1), 4096)
    test = _linear_system(jax.random.PRNGKey(2), 512)
    before = float(ens.one_step_error(state, test[0], test[1], test[2]))

    @jax.jit
    def train(state, key):
        def step(state, key):
            idx = jax.random.randint(key, (5, 256), 0, s.shape[0])
            return ens.update(state, s[idx], a[idx], nxt[idx], r[idx])

        return jax.lax.scan(step, state, jax.random.split(key, 3000))

    state, losses = train(state, jax.random.PRNGKey(3))
    after = float(ens.one_step_error(state, test[0], test[1], test[2]))
    # The change per step is ~0.1; a fitted model predicts it to well under 1% of its variance.
    assert after < 1e-4 < before, (before, after)
    assert float(losses[-1]) < float(losses[0])
    # Sampled predictions: one member per sample, close to the truth, reward too.
    model = LearnedDynamics(make_env("point_mass"), ens)
    obs, pred_obs, pred_r, _ = model.step(state, test[0], test[1], jax.random.PRNGKey(4))
    print("sampled error", np.abs(pred_obs - test[2]).mean(), np.abs(pred_r - test[3]).mean())
    assert np.abs(pred_obs - test[2]).mean() < 0.02
    assert np.abs(pred_r - test[3]).mean() < 0.02


def test_ensemble_sample_uses_every_member_and_keeps_batch_shape():
    ens = Ensemble(2, 1, members=5, hidden=(8,))
    state = ens.init(jax.random.PRNGKey(0))
    obs = jnp.ones((7, 2))  # 7 is not a multiple of 5: exercises the padding
    nxt, r = ens.sample(state, obs, jnp.zeros((7, 1)), jax.random.PRNGKey(1))
    assert nxt.shape == (7, 2) and r.shape == (7,)
    assert np.all(np.isfinite(nxt))
    # Identical inputs, different members (and noise): predictions differ across the batch.
    assert np.unique(np.round(np.asarray(nxt[:, 0]), 6)).size > 1


def test_oracle_rollout_is_differentiable_in_the_actions():
    env = make_env("inverted_pendulum")
    oracle = OracleDynamics(env)
    s0 = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 4))
    q, qd = jax.vmap(env.physics)(s0)

    def total_reward(scale):
        act = lambda obs, key: (jnp.tanh(scale * obs[:, :1]), jnp.zeros(obs.shape[0]))
        roll = rollout(oracle, None, act, s0.obs, q, qd, 3, jax.random.PRNGKey(1))
        return roll.reward.sum() + roll.last_obs.sum()

    g = jax.jit(jax.grad(total_reward))(1.0)
    assert np.isfinite(g) and abs(float(g)) > 0


def test_rollout_masks_after_termination():
    env = make_env("point_mass")
    oracle = OracleDynamics(env)
    # Start at x = 1.95 moving right: terminates (|x| > 2) in the first step.
    obs = jnp.array([[1.95, 1.0], [0.0, 0.0]])
    act = lambda o, key: (jnp.ones((o.shape[0], 1)), jnp.full(o.shape[0], 0.5))
    roll = rollout(oracle, None, act, obs, obs[:, :1], obs[:, 1:], 4, jax.random.PRNGKey(0))
    assert roll.discount_mask[0].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert roll.discount_mask[1].tolist() == [1.0, 1.0, 1.0, 1.0]
    assert float(roll.reward[0, 0]) != 0.0 and roll.reward[0, 1:].tolist() == [0.0] * 3
    assert roll.logp[0].tolist() == [0.5, 0.0, 0.0, 0.0, 0.0]
    assert not bool(roll.alive_last[0]) and bool(roll.alive_last[1])

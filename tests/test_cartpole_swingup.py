"""Tests for vebench.envs.cartpole_swingup (generalized backend; jitted once per module)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vebench.envs.cartpole_swingup import CartpoleSwingup, terminated

ENV = CartpoleSwingup(backend="generalized")
RESET = jax.jit(ENV.reset)
STEP = jax.jit(ENV.step)
INIT = jax.jit(ENV.pipeline_init)
ZERO = jnp.zeros((1,))


def _state(q, qd):
    """An env State with the given [x, theta] and [x_dot, theta_dot]."""
    base = RESET(jax.random.PRNGKey(0))
    ps = INIT(jnp.asarray(q, jnp.float32), jnp.asarray(qd, jnp.float32))
    return base.replace(pipeline_state=ps, obs=ENV._get_obs(ps))


def test_reset_pole_down():
    s = RESET(jax.random.PRNGKey(1))
    assert s.obs.shape == (5,)
    assert abs(float(s.obs[1]) + 1.0) < 1e-2  # cos(theta) ~ -1: hanging down
    assert abs(float(s.obs[0])) < 0.1
    assert float(s.reward) == 0.0 and float(s.done) == 0.0
    assert s.metrics == {} and s.info == {}
    assert ENV.action_size == 1


@pytest.mark.parametrize("backend", ["generalized", "positional", "spring"])
def test_control_step_is_10ms(backend):
    assert CartpoleSwingup(backend=backend).dt == pytest.approx(0.01)


def test_reward_range_and_extremes():
    down = STEP(_state([0.0, np.pi], [0.0, 0.0]), ZERO)
    up = STEP(_state([0.0, 0.0], [0.0, 0.0]), ZERO)
    assert float(down.reward) < 1e-3
    assert float(up.reward) > 0.99
    # random states and actions, batched: reward stays in [0, 1]
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform([-3.0, -4.0], [3.0, 4.0])
        qd = rng.uniform([-10.0, -30.0], [10.0, 30.0])
        a = rng.uniform(-2.0, 2.0, size=(1,))
        r = float(STEP(_state(q, qd), jnp.asarray(a, jnp.float32)).reward)
        assert 0.0 <= r <= 1.0


def test_hinge_unlimited_full_rotations():
    s = _state([0.0, 0.0], [0.0, 15.0])
    angles, cosines = [], []
    for _ in range(300):
        s = STEP(s, ZERO)
        angles.append(float(jnp.arctan2(s.obs[2], s.obs[1])))
        cosines.append(float(s.obs[1]))
    total = np.unwrap(np.array(angles))
    assert np.all(np.isfinite(total))
    assert abs(total[-1] - total[0]) > 4 * np.pi  # at least two full turns
    first_down = int(np.argmax(np.array(cosines) < -0.99))
    assert cosines[first_down] < -0.99 and max(cosines[first_down:]) > 0.99


def test_termination():
    for x in (1.05, -1.05):
        s = STEP(_state([x, 0.0], [0.0, 0.0]), ZERO)
        assert float(s.done) == 1.0
        assert bool(terminated(s.obs))
    s = STEP(_state([0.0, np.pi], [0.0, 0.0]), ZERO)
    assert float(s.done) == 0.0
    assert not bool(terminated(s.obs))


def test_terminated_batched_agrees_with_done():
    xs = np.array([-1.5, -1.01, -0.5, 0.0, 0.99, 1.02, 2.0])
    steps = [STEP(_state([x, 0.3], [0.0, 0.0]), ZERO) for x in xs]
    obs = jnp.stack([s.obs for s in steps])
    done = np.array([float(s.done) for s in steps])
    np.testing.assert_array_equal(np.asarray(terminated(obs), np.float32), done)
    np.testing.assert_array_equal(done, (np.abs(np.asarray(obs[:, 0])) > 1.0).astype(np.float32))
    assert terminated(obs.reshape(7, 1, 5)).shape == (7, 1)


def test_reward_differentiable_wrt_action():
    s0 = _state([0.2, 0.5], [0.1, -0.3])

    @jax.jit
    @jax.grad
    def reward_after(a):
        s, _ = jax.lax.scan(lambda s, _: (ENV.step(s, a), None), s0, None, length=3)
        return s.reward

    g = reward_after(jnp.array([0.3]))
    assert g.shape == (1,)
    assert bool(jnp.all(jnp.isfinite(g))) and float(jnp.abs(g).sum()) > 0.0

    def reward_fd(a):  # same rollout with the jitted step, for a central difference
        s = s0
        for _ in range(3):
            s = STEP(s, jnp.array([a]))
        return float(s.reward)

    eps = 1e-2
    fd = (reward_fd(0.3 + eps) - reward_fd(0.3 - eps)) / (2 * eps)
    assert float(g[0]) == pytest.approx(fd, rel=0.05, abs=1e-4)

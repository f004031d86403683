"""The 'paper' variant: each environment as the paper's authors ran it.

Hand-worked numbers come from the constants of the authors' code (their legacy-Brax system
configs and env files, `danielpalen/value_expansion`), not from vebench.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

from vebench.envs import cartpole as cp
from vebench.envs import make_env

# The authors' agent step (their dt x action repeat) and episode length in agent steps
# (1000 control steps / action repeat).
AUTHORS_STEP_S = {
    "inverted_pendulum": 0.16,
    "cartpole_swingup": 0.08,
    "hopper": 0.04,
    "walker2d": 0.04,
    "halfcheetah": 0.05,
}
AUTHORS_EPISODE = {
    "inverted_pendulum": 250,
    "cartpole_swingup": 500,
    "hopper": 500,
    "walker2d": 500,
    "halfcheetah": 1000,
}


@pytest.mark.parametrize("name", sorted(AUTHORS_STEP_S))
def test_agent_step_duration_and_episode_length_are_the_authors(name):
    env = make_env(name, variant="paper")
    assert env.dt == pytest.approx(AUTHORS_STEP_S[name], rel=1e-6)
    assert env.max_episode_steps == AUTHORS_EPISODE[name]


def test_closed_form_cartpole_steps_as_brax_generalized_on_the_same_mjcf():
    from brax.generalized import pipeline
    from brax.io import mjcf

    sys = mjcf.loads(cp.mjcf()).replace(matrix_inv_iterations=0)
    brax_step = jax.jit(lambda s, a: pipeline.step(sys, s, a))
    ours = jax.jit(
        lambda q, qd, a: jax.lax.scan(
            lambda c, _: (cp.substep(*c, a), None), (q, qd), None, length=32
        )[0]
    )
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, qd = rng.uniform(-1, 1, 2).astype(np.float32), rng.uniform(-2, 2, 2).astype(np.float32)
        a = rng.uniform(-1, 1, 1).astype(np.float32)
        state = pipeline.init(sys, jnp.asarray(q), jnp.asarray(qd))
        for _ in range(32):
            state = brax_step(state, jnp.asarray(a))
        q_ours, qd_ours = ours(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(a))
        np.testing.assert_allclose(q_ours, state.q, atol=1e-4)
        np.testing.assert_allclose(qd_ours, state.qd, atol=1e-4)


def test_inverted_pendulum_falls_in_the_closed_form_time():
    """Released at rest at 0.05 rad with zero force, the pole passes the authors' termination
    angle (cos = 1/3) after the time that energy and horizontal-momentum conservation give:
    t = integral of d(theta) / theta_dot(theta) with
    theta_dot^2 = 2 m g r (cos th0 - cos th) / (I + m r^2 - (m r cos th)^2 / (M + m))."""
    M, m, r, inertia, g = 10.471975, 5.0185914, 0.3, 1.0, 9.81
    th0, th_end = 0.05, math.acos(1.0 / 3.0)

    def dt_dtheta(th):
        kinetic = inertia + m * r * r - (m * r * math.cos(th)) ** 2 / (M + m)
        return 1.0 / math.sqrt(2 * m * g * r * (math.cos(th0) - math.cos(th)) / kinetic)

    expected = quad(dt_dtheta, th0, th_end)[0]  # about 1.18 s
    env = make_env("inverted_pendulum", variant="paper")
    step = jax.jit(env.step)
    state, steps = env.restore(jnp.array([0.0, th0]), jnp.zeros(2)), 0
    while True:
        state, reward, done = step(state, jnp.zeros(1))
        steps += 1
        assert float(reward) == 1.0  # 1 per agent step, the last included
        if bool(done):
            break
    fell_after = steps * env.dt  # resolution: one agent step, 0.16 s
    assert abs(fell_after - expected) <= 0.1 * expected + env.dt
    # At substep resolution (0.005 s) the crossing is within 10% of the closed form.
    q, qd, substeps = jnp.array([0.0, th0]), jnp.zeros(2), 0
    sub = jax.jit(cp.substep)
    while float(jnp.cos(q[1])) > 1.0 / 3.0:
        q, qd = sub(q, qd, jnp.zeros(1))
        substeps += 1
    assert abs(substeps * cp.SUBSTEP_S - expected) <= 0.1 * expected


def test_inverted_pendulum_reward_termination_and_observation():
    env = make_env("inverted_pendulum", variant="paper")
    alive = env.restore(jnp.array([0.2, 1.2]), jnp.zeros(2))  # height 0.3 cos 1.2 + 0.1 = 0.209
    dead = env.restore(jnp.array([0.2, 1.3]), jnp.zeros(2))  # 0.3 cos 1.3 + 0.1 = 0.180
    assert env.obs_size == 5
    np.testing.assert_allclose(alive.obs, [0.2, math.cos(1.2), math.sin(1.2), 0.0, 0.0], rtol=1e-6)
    assert env.terminated(jnp.stack([alive.obs, dead.obs])).tolist() == [False, True]
    _, reward, done = jax.jit(env.step)(dead, jnp.zeros(1))
    assert float(reward) == 1.0 and bool(done)


def test_cartpole_reward_and_termination_by_hand():
    # x = 0.5, theta = 0.3, theta_dot = 1, u = 0.5: upright (cos 0.3 + 1) / 2 = 0.977668,
    # centered (1 + exp(-0.5 (0.25 * 2.145966)^2)) / 2 = 0.932982, small_control
    # (4 + 1 - 0.5^2) / 5 = 0.95, small_velocity (1 + exp(-0.5 (0.2 * 2.145966)^2)) / 2 =
    # 0.956005; product 0.828417.
    obs = jnp.array([0.5, math.cos(0.3), math.sin(0.3), 0.0, 1.0])
    assert float(cp.swingup_reward(obs, jnp.array([0.5]))) == pytest.approx(0.828417, abs=1e-5)
    env = make_env("cartpole_swingup", variant="paper")
    crafted = jnp.array([[0.99, -1, 0, 0, 0], [1.01, -1, 0, 0, 0], [-1.01, 1, 0, 0, 0]])
    assert env.terminated(crafted).tolist() == [False, True, True]
    start = env.reset(jax.random.PRNGKey(0))
    assert float(start.obs[1]) < -0.999 and float(start.obs[0]) == 0.0  # hanging down, centred


def _step_reward(env, action):
    """(reward, forward displacement of the torso / dt) of one agent step from a reset."""
    state = env.reset(jax.random.PRNGKey(1))
    nxt, reward, _ = jax.jit(env.step)(state, action)
    x0 = state.sim.pipeline_state.x.pos[0, 0]
    x1 = nxt.sim.pipeline_state.x.pos[0, 0]
    return float(reward), float((x1 - x0) / env.dt)


@pytest.mark.parametrize(
    "name,healthy,ctrl", [("hopper", 1.0, 1e-3), ("walker2d", 1.0, 1e-3), ("halfcheetah", 0.0, 0.1)]
)
def test_locomotion_reward_is_one_reward_per_agent_step(name, healthy, ctrl):
    """forward velocity over the whole agent step + healthy reward - ctrl * |a|^2, once."""
    env = make_env(name, variant="paper")
    action = jnp.full(env.action_size, 0.5)
    reward, velocity = _step_reward(env, action)
    expected = velocity + healthy - ctrl * float(jnp.sum(action**2))
    assert reward == pytest.approx(expected, rel=1e-4, abs=1e-4)


def test_locomotion_terminations_follow_the_authors():
    hopper = make_env("hopper", variant="paper")
    obs = jnp.zeros((3, hopper.obs_size))
    obs = obs.at[0, 0].set(0.69).at[1, 0].set(0.71).at[1, 1].set(0.5).at[2, 0].set(1.3)
    assert hopper.terminated(obs).tolist() == [True, False, False]  # no angle rule
    assert make_env("hopper", variant="brax").terminated(obs).tolist() == [True, True, False]
    walker = make_env("walker2d", variant="paper")
    obs = jnp.zeros((3, walker.obs_size)).at[0, 0].set(0.75).at[1, 0].set(2.01).at[2, 0].set(1.2)
    obs = obs.at[2, 1].set(1.5)  # tilted, still alive
    assert walker.terminated(obs).tolist() == [False, True, False]
    assert make_env("walker2d", variant="brax").terminated(obs).tolist() == [True, True, True]
    cheetah = make_env("halfcheetah", variant="paper")
    assert not bool(cheetah.terminated(jnp.full((1, cheetah.obs_size), 50.0)).any())

"""Environments: defaults, termination functions, and the oracle restored from (q, qd).

The oracle check: after a few random steps, restoring the physics state (q, qd) and stepping with
the same action must reproduce the real environment's step (observation, reward, termination and
next physics state) within STEPPED, for every environment of the study.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vebench.dynamics import OracleDynamics
from vebench.envs import ENV_DEFAULTS, VARIANTS, default_backend, make_env
from vebench.envs.brax_env import BraxEnv
from vebench.envs.core import step_and_reset

STUDY_ENVS = ["inverted_pendulum", "cartpole_swingup", "hopper", "walker2d", "halfcheetah"]
# Absolute tolerance on observations / next physics state, relative on reward. The restore goes
# through the backend's forward kinematics from (q, qd), which reproduces the carried maximal
# coordinates to float32 rounding (RESTORED); one step of the contact solver from there amplifies
# that rounding (STEPPED: Walker2d's joint velocities by up to 1.7e-4 on an AMD EPYC's float
# paths), while a restore that lost or misplaced a coordinate is off by orders more.
RESTORED = {"atol": 1e-4, "rtol": 1e-4}
STEPPED = {"atol": 1e-3, "rtol": 1e-3}


def _oracle_vs_real(env, key):
    """Run 5 random agent steps, then step (a) the real state and (b) the restored state."""
    reset_key, act_key = jax.random.split(key)

    def warmup(state, k):
        nxt, _, _ = env.step(state, jax.random.uniform(k, (env.action_size,), minval=-1, maxval=1))
        return nxt, None

    state = jax.lax.scan(warmup, env.reset(reset_key), jax.random.split(act_key, 5))[0]
    action = jax.random.uniform(jax.random.fold_in(key, 1), (env.action_size,), minval=-1, maxval=1)
    real, real_reward, real_term = env.step(state, action)
    oracle = OracleDynamics(env)
    q, qd = env.physics(state)
    carry = oracle.start(None, state.obs[None], q[None], qd[None])
    nxt, obs, reward, term = oracle.step(None, carry, action[None], key)
    restored_obs = env.restore(q, qd).obs
    return dict(
        state_obs=state.obs,
        restored_obs=restored_obs,
        real_obs=real.obs,
        oracle_obs=obs[0],
        real_reward=real_reward,
        oracle_reward=reward[0],
        real_term=real_term,
        oracle_term=term[0],
        real_physics=jnp.concatenate(env.physics(real)),
        oracle_physics=jnp.concatenate(env.physics(jax.tree.map(lambda x: x[0], nxt))),
    )


# One (environment, variant) per distinct simulator: every environment in the paper variant, and
# the brax variant where its physics differ (Brax's cart-poles against the closed-form ones). A
# locomotion environment's two variants are one Brax pipeline, restored from (q, qd) by the same
# code; they differ in termination constants (PAPER_BRAX_KWARGS; test_paper_envs checks both
# from observations) and in counting a step's frames (Brax's n_frames, or the wrapper's action
# repeat, which the brax cart-poles exercise here). Compiling a locomotion pair's physics three
# times over took one to two minutes per pair on a 2-core CPU.
SIMULATORS = [(name, "paper") for name in STUDY_ENVS] + [
    (name, "brax") for name in ("inverted_pendulum", "cartpole_swingup")
]


@pytest.mark.parametrize("name, variant", SIMULATORS)
def test_oracle_restore_matches_real_step(name, variant):
    env = make_env(name, variant=variant)
    out = jax.jit(lambda k: _oracle_vs_real(env, k))(jax.random.PRNGKey(3))
    np.testing.assert_allclose(out["restored_obs"], out["state_obs"], **RESTORED)
    np.testing.assert_allclose(out["oracle_obs"], out["real_obs"], **STEPPED)
    np.testing.assert_allclose(out["oracle_reward"], out["real_reward"], **STEPPED)
    np.testing.assert_allclose(out["oracle_physics"], out["real_physics"], **STEPPED)
    assert bool(out["oracle_term"]) == bool(out["real_term"])


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("name", STUDY_ENVS)
def test_defaults_follow_the_paper_table(name, variant):
    d = ENV_DEFAULTS[name]
    env = make_env(name, variant=variant)
    assert env.action_repeat == d.action_repeat
    assert env.max_episode_steps == d.episode_length // d.action_repeat
    assert env.backend == default_backend(name, variant)


def test_unknown_variant_and_unavailable_backend_are_refused():
    with pytest.raises(ValueError, match="unknown variant 'gym'; allowed: paper, brax"):
        make_env("hopper", variant="gym")
    with pytest.raises(ValueError, match="allowed: analytic"):
        make_env("inverted_pendulum", variant="paper", backend="spring")


def test_brax_termination_function_agrees_with_environment():
    env = make_env("inverted_pendulum", variant="brax")
    q = jnp.array([0.0, 0.3])  # pole beyond 0.2 rad
    state = env.restore(q, jnp.zeros(2))
    _, _, term = jax.jit(env.step)(state, jnp.zeros(1))
    assert bool(term) and bool(env.terminated(state.obs))
    upright = env.restore(jnp.zeros(2), jnp.zeros(2))
    assert not bool(env.terminated(upright.obs))


def test_brax_hopper_termination_from_observation():
    env = make_env("hopper", variant="brax")
    fallen = jnp.zeros(env.obs_size).at[0].set(0.5).at[1].set(0.0)  # torso too low
    tilted = jnp.zeros(env.obs_size).at[0].set(1.2).at[1].set(0.3)  # too tilted
    healthy = jnp.zeros(env.obs_size).at[0].set(1.25)
    assert env.terminated(jnp.stack([fallen, tilted, healthy])).tolist() == [True, True, False]


def test_step_and_reset_keeps_true_successor_and_truncates():
    env = make_env("point_mass", episode_length=3)
    state = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(lambda s, k: step_and_reset(env, s, jnp.array([0.1]), k, jnp.zeros(())))
    flags = []
    for i in range(3):
        before = state
        state, tr = step(state, jax.random.PRNGKey(i + 1))
        flags.append(bool(tr.truncated))
        np.testing.assert_allclose(tr.obs, before.obs)
    assert flags == [False, False, True]
    assert int(state.t) == 0  # reset after the time limit
    assert not np.allclose(tr.next_obs, state.obs)  # stored successor is not the reset obs


def _state_signatures(env) -> int:
    """How many abstract signatures (shape, dtype, weak type) a reset and a stepped state have."""
    key, action = jax.random.PRNGKey(0), jnp.zeros((env.action_size,))
    reset = jax.eval_shape(env.reset, key)
    stepped = jax.eval_shape(lambda s: env.step(s, action)[0], reset)
    return len(
        {
            tuple((x.shape, x.dtype, x.weak_type) for x in jax.tree.leaves(t))
            for t in (reset, stepped)
        }
    )


def test_a_brax_env_traces_its_physics_once_per_shape_across_programs():
    """Brax's step, reset and restore are jitted once per environment, so the several programs
    that call them (prefill, interval, evaluate, diagnostics) trace the physics once per shape
    and not at every call; the values are those of the functions called without the jit. (The
    cheapest BraxEnv, Brax's own inverted pendulum: the wrapping is the same for every env, and
    Hopper's physics took a minute and a half to compile and run op by op here.)"""
    env = make_env("inverted_pendulum", variant="brax")
    assert isinstance(env, BraxEnv)
    traced = {"step": 0, "reset": 0}

    def counted(name, fn):
        def wrapper(*args):
            traced[name] += 1
            return fn(*args)

        return wrapper

    # This env's own Brax instance: the counters leave no other test's env touched.
    env._env.step, env._env.reset = counted("step", env._env.step), counted("reset", env._env.reset)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    action = jnp.full((env.action_size,), 0.3)

    def two_steps(key):
        state = env.reset(key)
        return env.step(env.step(state, action)[0], action)

    first = jax.jit(two_steps)(keys[0])
    # Once per abstract signature of the state (in some envs a reset state and a stepped one
    # differ in weak types), read off another instance so that this one's caches stay cold.
    once = {"step": _state_signatures(make_env("inverted_pendulum", variant="brax")), "reset": 1}
    assert traced == once
    batched = jax.jit(jax.vmap(two_steps))(keys)
    again = jax.jit(lambda k: env.step(env.reset(k), -action))(keys[1])
    assert traced == once  # the other programs traced no physics
    # The reference: the methods as written (not the instance's jitted ones), in one program
    # of their own (op by op they took most of this test's time).
    step, reset = functools.partial(BraxEnv.step, env), functools.partial(BraxEnv.reset, env)
    expected = jax.jit(lambda k: step(step(reset(k), action)[0], action))(keys[0])
    for got in (first, jax.tree.map(lambda x: x[0], batched)):
        np.testing.assert_allclose(got[0].obs, expected[0].obs, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(got[1], expected[1], rtol=1e-6, atol=1e-6)
    expected = jax.jit(lambda k: step(reset(k), -action))(keys[1])
    np.testing.assert_allclose(again[0].obs, expected[0].obs, rtol=1e-6, atol=1e-6)

"""Critic and actor expansion end to end: hand-rolled rollouts, the H = 0 reductions, gradients."""

import jax
import jax.numpy as jnp
import numpy as np

from vebench import expansion as ve
from vebench.agents.actor_critic import ActorCritic, AgentConfig
from vebench.agents.networks import Normalizer
from vebench.dynamics import LearnedDynamics, OracleDynamics
from vebench.ensemble import Ensemble
from vebench.envs import Transition, make_env
from vebench.envs.point_mass import DT

ALPHA, GAMMA, LOGP = 0.3, 0.9, 0.25


def act(obs, key):
    """A deterministic test policy a = tanh(x - v) with a fixed log-density."""
    return jnp.tanh(obs[:, :1] - obs[:, 1:]), jnp.full(obs.shape[0], LOGP)


def q_value(obs, action):
    return obs[:, 0] + 2.0 * obs[:, 1] - action[:, 0]


def _point_mass_step(x, v, u):
    v = v + DT * u
    x = x + DT * v
    return x, v, -(x**2) - 0.01 * u**2


def _batch(obs, next_obs, reward, terminated):
    b = obs.shape[0]
    return Transition(
        obs=obs,
        action=jnp.zeros((b, 1)),
        reward=reward,
        next_obs=next_obs,
        terminated=terminated,
        truncated=jnp.zeros(b, bool),
        q=obs[:, :1],
        qd=obs[:, 1:],
        next_q=next_obs[:, :1],
        next_qd=next_obs[:, 1:],
        behaviour_logp=jnp.zeros(b),
    )


def test_critic_expansion_matches_a_hand_rolled_target():
    env = make_env("point_mass")
    next_obs = jnp.array([[0.3, -0.2], [1.99, 1.0]])  # the second terminates in the model
    batch = _batch(jnp.zeros((2, 2)), next_obs, jnp.array([0.5, 0.5]), jnp.zeros(2, bool))
    got = ve.critic_expansion_target(
        OracleDynamics(env), None, act, q_value, batch, ALPHA, GAMMA, 2, 1, jax.random.PRNGKey(0)
    )
    want = []
    for x, v in np.asarray(next_obs, np.float64):
        target, discount, alive = 0.5, GAMMA, True
        for _ in range(2):  # two model steps from s'
            u = np.tanh(x - v)
            x, v, r = _point_mass_step(x, v, u)
            target += discount * (-ALPHA * LOGP + r)
            if abs(x) > 2.0:
                alive = False
                break
            discount *= GAMMA
        if alive:
            u = np.tanh(x - v)
            target += discount * (x + 2 * v - u - ALPHA * LOGP)
        want.append(target)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_h0_critic_expansion_is_the_sac_target():
    env = make_env("point_mass")
    next_obs = jnp.array([[0.3, -0.2], [0.1, 0.4]])
    batch = _batch(jnp.zeros((2, 2)), next_obs, jnp.array([0.5, 1.0]), jnp.array([False, True]))
    got = ve.critic_expansion_target(
        OracleDynamics(env), None, act, q_value, batch, ALPHA, GAMMA, 0, 1, jax.random.PRNGKey(0)
    )
    a, logp = act(next_obs, None)
    sac = batch.reward + GAMMA * (1 - batch.terminated) * (q_value(next_obs, a) - ALPHA * logp)
    np.testing.assert_allclose(got, sac, rtol=1e-6)


def test_h0_actor_expansion_is_the_sac_actor_loss():
    obs = jnp.array([[0.3, -0.2], [0.1, 0.4]])
    batch = _batch(obs, obs, jnp.zeros(2), jnp.zeros(2, bool))
    loss, _ = ve.actor_expansion_objective(
        None, None, act, q_value, batch, ALPHA, GAMMA, 0, 1, jax.random.PRNGKey(0)
    )
    a, logp = act(obs, None)
    np.testing.assert_allclose(loss, (ALPHA * logp - q_value(obs, a)).mean(), rtol=1e-6)


def _agent(env, model, horizon=3):
    cfg = AgentConfig(
        agent="sac",
        expansion="actor",
        horizon=horizon,
        particles=2,
        discount=0.95,
        tau=0.005,
        actor_lr=3e-4,
        critic_lr=3e-4,
        alpha_lr=5e-5,
        init_alpha=1.0,
        target_entropy=-0.5,
        ddpg_noise=0.1,
        retrace_lambda=1.0,
        hidden=(32, 32),
    )
    return ActorCritic(cfg, env.obs_size, env.action_size, model)


def _actor_expansion_grad(env, model, model_params):
    agent = _agent(env, model)
    state = agent.init(jax.random.PRNGKey(0))
    resets = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), 16))
    q, qd = jax.vmap(env.physics)(resets)
    batch = Transition(
        obs=resets.obs,
        action=jnp.zeros((16, env.action_size)),
        reward=jnp.zeros(16),
        next_obs=resets.obs,
        terminated=jnp.zeros(16, bool),
        truncated=jnp.zeros(16, bool),
        q=q,
        qd=qd,
        next_q=q,
        next_qd=qd,
        behaviour_logp=jnp.zeros(16),
    )
    norm = Normalizer.create(env.obs_size).update(resets.obs)

    def loss(policy):
        return ve.actor_expansion_objective(
            model,
            model_params,
            agent.act_fn(policy, norm),
            agent.q_fn(state.critic, norm),
            batch,
            1.0,
            0.95,
            3,
            2,
            jax.random.PRNGKey(2),
        )[0]

    grads = jax.jit(jax.grad(loss))(state.policy)
    flat = np.concatenate([np.ravel(g) for g in jax.tree.leaves(grads)])
    return flat


def test_actor_expansion_gradient_through_the_oracle_is_finite_and_nonzero():
    env = make_env("inverted_pendulum")
    flat = _actor_expansion_grad(env, OracleDynamics(env), None)
    assert np.all(np.isfinite(flat)) and np.abs(flat).max() > 0


def test_actor_expansion_gradient_through_the_learned_model_is_finite_and_nonzero():
    env = make_env("point_mass")
    ensemble = Ensemble(env.obs_size, env.action_size, hidden=(32, 32))
    flat = _actor_expansion_grad(
        env, LearnedDynamics(env, ensemble), ensemble.init(jax.random.PRNGKey(5))
    )
    assert np.all(np.isfinite(flat)) and np.abs(flat).max() > 0


def _window(terminated, truncated):
    """One window of K = 3 transitions with obs = [t, 0], action = [t / 10], reward = t + 1."""
    t = jnp.arange(3.0)
    obs = jnp.stack([t, jnp.zeros(3)], -1)[None]
    nxt = jnp.stack([t + 0.5, jnp.zeros(3)], -1)[None]  # a successor distinct from obs_{j+1}
    return Transition(
        obs=obs,
        action=(t / 10)[None, :, None],
        reward=(t + 1)[None],
        next_obs=nxt,
        terminated=jnp.array([terminated]),
        truncated=jnp.array([truncated]),
        q=obs[..., :1],
        qd=obs[..., 1:],
        next_q=nxt[..., :1],
        next_qd=nxt[..., 1:],
        behaviour_logp=jnp.log(jnp.array([[0.5, 0.5, 0.25]])),
    )


def _window_fns():
    act = lambda obs, key: (jnp.zeros(obs.shape[:-1] + (1,)), jnp.full(obs.shape[:-1], LOGP))
    q = lambda obs, a: obs[..., 0] * 10.0 + a[..., 0]
    log_pi = lambda obs, a: jnp.log(jnp.where(obs[..., 0] < 1.5, 1.0, 0.125))  # pi(1)=1, pi(2)=1/8
    return act, q, log_pi


def test_retrace_target_indices_by_hand():
    act, q, log_pi = _window_fns()
    v = lambda x: 10.0 * x - ALPHA * LOGP  # V(next_obs) with a' = 0
    # c_1 = min(1, 1/0.5) = 1; c_2 = min(1, 0.125/0.25) = 0.5; q_1 = Q([1,0], 0.1) = 10.1,
    # q_2 = Q([2,0], 0.2) = 20.2; successors 0.5, 1.5, 2.5; rewards 1, 2, 3.
    g2 = 3 + GAMMA * v(2.5)
    g1 = 2 + GAMMA * (v(1.5) - 0.5 * 20.2 + 0.5 * g2)
    g0 = 1 + GAMMA * (v(0.5) - 1.0 * 10.1 + 1.0 * g1)
    got = ve.retrace_target(
        _window([False] * 3, [False] * 3), act, q, log_pi, ALPHA, GAMMA, 1.0, jax.random.PRNGKey(0)
    )
    np.testing.assert_allclose(got, [g0], rtol=1e-6)


def test_retrace_target_stops_at_truncation_and_termination():
    act, q, log_pi = _window_fns()
    v = lambda x: 10.0 * x - ALPHA * LOGP
    # Truncated after transition 0: bootstrap V of its own successor (0.5), nothing after.
    got = ve.retrace_target(
        _window([False] * 3, [True, False, False]),
        act,
        q,
        log_pi,
        ALPHA,
        GAMMA,
        1.0,
        jax.random.PRNGKey(0),
    )
    np.testing.assert_allclose(got, [1 + GAMMA * v(0.5)], rtol=1e-6)
    # Terminated at transition 0: the reward alone.
    got = ve.retrace_target(
        _window([True, False, False], [False] * 3),
        act,
        q,
        log_pi,
        ALPHA,
        GAMMA,
        1.0,
        jax.random.PRNGKey(0),
    )
    np.testing.assert_allclose(got, [1.0], rtol=1e-6)


def test_actor_expansion_has_no_pathwise_signal_when_every_rollout_ends_before_h():
    """InvertedPendulum pays 1 per step alive whatever the action, so AE's objective without
    entropy reaches the policy only through rollouts alive at step H. From the random prefill
    with the initial policy, no 20-step rollout is (the pole falls in about 9 steps): the
    gradient is exactly 0. At H = 1 most rollouts are alive and the gradient is not 0."""
    from vebench.diagnostics import actor_expansion_signal
    from vebench.spec import RunSpec
    from vebench.train import make_train

    out = {}
    for h in (1, 20):
        spec = RunSpec(env="inverted_pendulum", expansion="actor", model="oracle", horizon=h)
        p = make_train(spec).programs
        state = jax.jit(p.prefill)(jax.jit(p.init)(jax.random.PRNGKey(0)))
        out[h] = [float(x) for x in jax.jit(lambda s, p=p: actor_expansion_signal(p, s))(state)]
    assert out[20] == [0.0, 0.0]
    assert out[1][0] > 0.5 and out[1][1] > 0.1

"""Value expansion with a dynamics model: on-policy rollouts and the CE / AE targets built on them.

Time indices follow `vebench.targets`: a rollout from s_0 takes H model steps, producing rewards
r_1 ... r_H and states s_1 ... s_H, with a_j ~ pi(.|s_j) sampled at every visited state.
Everything after a terminal state is masked: its rewards, log-densities and values are zero and
its discounts are zero, and the model state is frozen so that no NaN from an invalid state leaks
into the targets or their gradients.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from vebench.targets import off_policy_returns, retrace_traces

# act(obs [B, O], key) -> (action [B, A], log pi(action) [B]); reparameterised for SAC.
ActFn = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]]
# value(obs [B, O], action [B, A]) -> min of the double-Q [B].
QFn = Callable[[jax.Array, jax.Array], jax.Array]
# log_pi(obs [..., O], action [..., A]) -> log pi(action|obs) [...] of the target policy.
LogPiFn = Callable[[jax.Array, jax.Array], jax.Array]


class Rollout(NamedTuple):
    """An H-step model rollout from s_0 (leading axis B).

    first_action [B, A]: a_0; logp [B, H+1]: log pi(a_j|s_j), j = 0..H (0 after termination);
    reward [B, H]: r_1..r_H; discount_mask [B, H]: 1 while alive after step j, else 0;
    last_obs [B, O]: s_H; last_action [B, A]: a_H; alive_last [B]: s_H is not past a terminal.
    """

    first_action: jax.Array
    logp: jax.Array
    reward: jax.Array
    discount_mask: jax.Array
    last_obs: jax.Array
    last_action: jax.Array
    alive_last: jax.Array


def rollout(
    model,
    model_params,
    act: ActFn,
    obs: jax.Array,
    q: jax.Array,
    qd: jax.Array,
    horizon: int,
    key: jax.Array,
    alive: jax.Array | None = None,
) -> Rollout:
    """Roll `model` for `horizon` steps from (obs, q, qd) with actions from `act`.

    `alive` [B] (default all True) marks start states that are valid; a rollout from an invalid
    one (e.g. the successor of a terminal transition) is fully masked.
    """
    batch = obs.shape[0]
    alive = jnp.ones((batch,), bool) if alive is None else alive
    key, act_key = jax.random.split(key)
    action, logp = act(obs, act_key)
    logp = jnp.where(alive, logp, 0.0)
    if horizon == 0:
        empty = jnp.zeros((batch, 0))
        return Rollout(action, logp[:, None], empty, empty, obs, action, alive)
    carry = model.start(model_params, obs, q, qd)
    # Rematerialise each model step in the backward pass of actor expansion instead of storing
    # the simulator's intermediates (measured: AE H=5 with the oracle on InvertedPendulum runs
    # about 25% more updates per second on a CPU). No effect on forward-only use.
    model_step = jax.checkpoint(model.step)

    def step(state, key):
        carry, obs, action, alive = state
        model_key, act_key = jax.random.split(key)
        nxt_carry, nxt_obs, reward, terminated = model_step(model_params, carry, action, model_key)
        keep = lambda new, old: jnp.where(  # noqa: E731
            alive.reshape(alive.shape + (1,) * (new.ndim - 1)), new, old
        )
        nxt_carry = jax.tree.map(keep, nxt_carry, carry)
        nxt_obs = keep(nxt_obs, obs)
        reward = jnp.where(alive, reward, 0.0)
        nxt_alive = alive & ~terminated
        nxt_action, nxt_logp = act(nxt_obs, act_key)
        nxt_logp = jnp.where(nxt_alive, nxt_logp, 0.0)
        out = (reward, nxt_alive.astype(reward.dtype), nxt_logp)
        return (nxt_carry, nxt_obs, nxt_action, nxt_alive), out

    (carry, last_obs, last_action, alive_last), (rewards, masks, logps) = jax.lax.scan(
        step, (carry, obs, action, alive), jax.random.split(key, horizon)
    )
    time_last = lambda x: jnp.moveaxis(x, 0, -1)  # noqa: E731
    return Rollout(
        first_action=action,
        logp=jnp.concatenate([logp[:, None], time_last(logps)], axis=-1),
        reward=time_last(rewards),
        discount_mask=time_last(masks),
        last_obs=last_obs,
        last_action=last_action,
        alive_last=alive_last,
    )


def soft_expansion_from(
    roll: Rollout,
    first_reward: jax.Array | None,
    first_discount,
    alpha,
    gamma: float,
    q_last: jax.Array,
) -> jax.Array:
    """The soft H-step return of a rollout, via `off_policy_returns` with c = 1.

    With `first_reward` given (critic expansion), the window starts one real transition earlier:
    G = r + first_discount * (-alpha log pi(a_0|s_0) + r_1 + ... ). Without it (actor
    expansion), G = r_1 + gamma (-alpha log pi(a_1|s_1) + r_2 + ...) = Q^H(s_0, a_0).
    On an on-policy trajectory with c = 1, v_t - c_t q_t = -alpha log pi(a_t|s_t) when v_t is
    evaluated at the rolled action, so the intermediate Q values cancel and are not computed.
    Returns [B].
    """
    v_last = jnp.where(roll.alive_last, q_last - alpha * roll.logp[:, -1], 0.0)
    bonus = -alpha * roll.logp[:, :-1]  # times 0..H-1 of the rollout
    discount = gamma * roll.discount_mask
    if first_reward is None:
        r_t, d_t, v_mid = roll.reward, discount, bonus[:, 1:]
    else:
        r_t = jnp.concatenate([first_reward[:, None], roll.reward], axis=-1)
        d_t = jnp.concatenate([first_discount[:, None], discount], axis=-1)
        v_mid = bonus
    v_t = jnp.concatenate([v_mid, v_last[:, None]], axis=-1)
    zeros = jnp.zeros(v_mid.shape)
    return off_policy_returns(zeros, v_t, r_t, d_t, jnp.ones_like(zeros))[..., 0]


def critic_expansion_particles(
    model,
    model_params,
    act: ActFn,
    q_target: QFn | None,
    batch,
    alpha,
    gamma: float,
    horizon: int,
    particles: int,
    key,
    chunk: int | None = None,
) -> jax.Array:
    """`particles` samples of the CE target for Q(s, a): r + gamma (Q^H(s', a') -
    alpha log pi(a'|s')), each from its own H-step rollout from the real successor s'. `batch`
    is a Transition [B]; returns [P, B]. With `q_target` None nothing is bootstrapped after
    step H (a soft Monte-Carlo return of H steps). `chunk` computes the particles `chunk` at a
    time (`lax.map` over vmapped chunks: memory of chunk x B rollouts) instead of all at once."""
    alive = ~batch.terminated
    first_discount = gamma * alive

    def one(key):
        roll = rollout(
            model,
            model_params,
            act,
            batch.next_obs,
            batch.next_q,
            batch.next_qd,
            horizon,
            key,
            alive,
        )
        q_last = (
            q_target(roll.last_obs, roll.last_action)
            if q_target is not None
            else jnp.zeros(roll.alive_last.shape)
        )
        return soft_expansion_from(roll, batch.reward, first_discount, alpha, gamma, q_last)

    keys = jax.random.split(key, particles)
    if chunk is None or chunk >= particles:
        return jax.vmap(one)(keys)
    return jax.lax.map(one, keys, batch_size=chunk)


def critic_expansion_target(
    model,
    model_params,
    act: ActFn,
    q_target: QFn,
    batch,
    alpha,
    gamma: float,
    horizon: int,
    particles: int,
    key,
) -> jax.Array:
    """CE target for Q(s, a): the mean of `critic_expansion_particles` over its P particles.
    Returns [B] (no gradient is meant to flow through it)."""
    return critic_expansion_particles(
        model, model_params, act, q_target, batch, alpha, gamma, horizon, particles, key
    ).mean(0)


def actor_expansion_objective(
    model,
    model_params,
    act: ActFn,
    q_fn: QFn,
    batch,
    alpha,
    gamma: float,
    horizon: int,
    particles: int,
    key,
):
    """AE objective: E[alpha log pi(a|s) - Q^H(s, a)] / (H + 1), differentiating through the
    model and the reparameterised actions, averaged over `particles`. Returns (loss [],
    log pi(a_0|s_0) [P, B])."""

    def one(key):
        roll = rollout(model, model_params, act, batch.obs, batch.q, batch.qd, horizon, key)
        q_last = q_fn(roll.last_obs, roll.last_action)
        if horizon == 0:
            value = q_last
        else:
            value = soft_expansion_from(roll, None, None, alpha, gamma, q_last)
        return alpha * roll.logp[:, 0] - value, roll.logp[:, 0]

    per_sample, logp0 = jax.vmap(one)(jax.random.split(key, particles))
    return per_sample.mean() / (horizon + 1), logp0


def retrace_target(
    window, act: ActFn, q_target: QFn, log_pi: LogPiFn, alpha, gamma: float, lambda_: float, key
) -> jax.Array:
    """Retrace target for Q(s_0, a_0) from replay windows (model-free), one sample of V.

    `window` is a Transition [B, K] of K = H + 1 consecutive transitions j = 0..K-1. In the
    indices of `off_policy_returns`: r_t, discount_t from transition j; v_t = V(next_obs_j) from
    each transition's own successor (so a truncated episode bootstraps from its true last
    state); q_t = Q(obs_{j+1}, action_{j+1}) and c_t = lambda min(1, pi/mu) of the action taken
    at obs_{j+1}, zero where transition j ended its episode (terminated or truncated), so the
    window never follows into the next episode. Returns [B].
    """
    next_action, next_logp = act(window.next_obs, key)
    v_t = q_target(window.next_obs, next_action) - alpha * next_logp  # [B, K]
    q_t = q_target(window.obs[:, 1:], window.action[:, 1:])  # [B, K-1]
    ended = jnp.logical_or(window.terminated[:, :-1], window.truncated[:, :-1])
    c_t = retrace_traces(
        log_pi(window.obs[:, 1:], window.action[:, 1:]),
        window.behaviour_logp[:, 1:],
        ended,
        lambda_,
    )
    discount_t = gamma * (1.0 - window.terminated)
    return off_policy_returns(q_t, v_t, window.reward, discount_t, c_t)[:, 0]

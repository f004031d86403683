"""Value targets as pure, batched functions: TD, H-step soft value expansion and Retrace.

Conventions (as rlax's): a window holds states s_0 ... s_K and K transitions. The argument name
carries the time index range in its docstring: ``r_t`` and ``discount_t`` at times [1, ..., K] are
the reward and discount received on arriving at s_t (so r_1 = R(s_0, a_0)); ``v_t`` at [1, ..., K]
are state values under pi; ``q_t`` and ``c_t`` at [1, ..., K-1] are action values and traces of the
actions taken at s_1 ... s_{K-1}. Time is the LAST axis; any leading axes are batch axes.
``discount_t`` already includes termination: gamma * (1 - terminal_t).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def td_target(r_t: jax.Array, discount_t: jax.Array, v_t: jax.Array) -> jax.Array:
    """One-step target r_1 + discount_1 * v_1 (all arrays of the same shape)."""
    return r_t + discount_t * v_t


def off_policy_returns(
    q_t: jax.Array, v_t: jax.Array, r_t: jax.Array, discount_t: jax.Array, c_t: jax.Array
) -> jax.Array:
    """General off-policy returns from Q and V (Retrace when c_t = lambda * min(1, pi/mu)).

    Args:
      q_t: [..., K-1] Q(s_t, a_t) under pi of the actions taken, times [1, ..., K-1].
      v_t: [..., K] V(s_t) under pi, times [1, ..., K].
      r_t: [..., K] rewards, times [1, ..., K].
      discount_t: [..., K] discounts (0 after a terminal), times [1, ..., K].
      c_t: [..., K-1] per-step traces, times [1, ..., K-1].

    Returns:
      [..., K] returns G at times [0, ..., K-1], from the recursion
      G_{K-1} = r_K + discount_K * v_K and
      G_t = r_{t+1} + discount_{t+1} * (v_{t+1} - c_{t+1} q_{t+1} + c_{t+1} G_{t+1}).
    """
    K = r_t.shape[-1]
    if v_t.shape[-1] != K or discount_t.shape[-1] != K:
        raise ValueError(
            f"v_t, r_t, discount_t need the same length K; got {v_t.shape}, "
            f"{r_t.shape}, {discount_t.shape}"
        )
    if q_t.shape[-1] != K - 1 or c_t.shape[-1] != K - 1:
        raise ValueError(f"q_t and c_t need length K-1 = {K - 1}; got {q_t.shape}, {c_t.shape}")
    last = r_t[..., -1] + discount_t[..., -1] * v_t[..., -1]
    if K == 1:
        return last[..., None]
    time_first = lambda x: jnp.moveaxis(x, -1, 0)  # noqa: E731
    # Inputs of step t (t = K-2 ... 0): r_{t+1}, discount_{t+1}, v_{t+1}, q_{t+1}, c_{t+1}.
    xs = tuple(
        time_first(x) for x in (r_t[..., :-1], discount_t[..., :-1], v_t[..., :-1], q_t, c_t)
    )

    def backward(g_next, x):
        r, d, v, q, c = x
        g = r + d * (v - c * q + c * g_next)
        return g, g

    _, gs = jax.lax.scan(backward, last, xs, reverse=True)
    return jnp.concatenate([jnp.moveaxis(gs, 0, -1), last[..., None]], axis=-1)


def retrace_traces(
    log_pi_t: jax.Array, log_mu_t: jax.Array, cut_t: jax.Array, lambda_: float = 1.0
) -> jax.Array:
    """Retrace traces c_t = lambda * min(1, pi(a_t|s_t) / mu(a_t|s_t)), zero where `cut_t`.

    `cut_t` marks steps whose transition must not be followed (the previous transition ended an
    episode, by termination or truncation, so s_t starts a different episode). Any shape.
    """
    ratio = jnp.exp(jnp.minimum(log_pi_t - log_mu_t, 0.0))
    return jnp.where(cut_t, 0.0, lambda_ * ratio)


def soft_value_expansion(
    r_t: jax.Array, discount_t: jax.Array, entropy_bonus_t: jax.Array, v_last: jax.Array
) -> jax.Array:
    """The H-step soft value expansion Q^H(s_0, a_0) of the paper, written as an explicit sum.

    Q^H = r_1 + sum_{t=1}^{K-1} Gamma_t (r_{t+1} + entropy_bonus_t) + Gamma_K v_K, with
    Gamma_t = prod_{j<=t} discount_j. This is the on-policy special case of `off_policy_returns`
    (c = 1, v_t - q_t = entropy_bonus_t = -alpha log pi(a_t|s_t)); kept as the reference it is
    tested against.

    Args:
      r_t: [..., K] rewards, times [1, ..., K]; discount_t: [..., K], times [1, ..., K].
      entropy_bonus_t: [..., K-1], -alpha log pi(a_t|s_t) at times [1, ..., K-1].
      v_last: [...], V(s_K).
    """
    gamma_t = jnp.cumprod(discount_t, axis=-1)
    rewards = r_t[..., 0] + jnp.sum(gamma_t[..., :-1] * (r_t[..., 1:] + entropy_bonus_t), axis=-1)
    return rewards + gamma_t[..., -1] * v_last

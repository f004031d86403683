"""Target distributions along training (the paper's appendix "Target Distributions and
Increasing Variance"): for replay samples (s, a), P particles of the H-step critic-expansion
target Q^H(s, a) for each H, and P particles of a long soft Monte-Carlo return Q^inf(s, a), all
rolled out with the oracle and the current policy.

Per H it reports, averaged over the samples (the paper's E_{s,a ~ D}):
    wasserstein  D_W({Q^inf_p}, {Q^H_p}), the 1-Wasserstein distance of the two particle sets
    target_mean  the mean of the particles {Q^H_p}
    target_var   the variance of the particles {Q^H_p}
and for the Monte-Carlo particles their mean and variance (mc_mean, mc_var).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vebench.expansion import critic_expansion_particles

# The paper's 10^4 samples x 100 particles are 10^6 rollouts; vmapping them all would hold every
# simulator state at once. 2^16 at a time is one chunk of ~1 GB of Brax state for the largest env.
ROLLOUTS_AT_ONCE = 65_536


def wasserstein_1d(x: jax.Array, y: jax.Array) -> jax.Array:
    """1-Wasserstein distance between the empirical distributions of x [P, B] and y [P, B] over
    their leading (particle) axis, for each of the B columns; equal particle counts, so it is
    the mean absolute difference of the sorted particles. Returns [B]."""
    return jnp.abs(jnp.sort(x, axis=0) - jnp.sort(y, axis=0)).mean(0)


def target_statistics(
    model,
    act,
    q_target,
    batch,
    alpha,
    gamma: float,
    horizons: tuple[int, ...],
    particles: int,
    mc_steps: int,
    key,
) -> dict[str, jax.Array]:
    """The statistics above as scalars: 'wasserstein_h{H}', 'target_mean_h{H}',
    'target_var_h{H}' for each H in `horizons`, and 'mc_mean', 'mc_var'. batch: a Transition
    [B] of replay samples; model: the oracle (`OracleDynamics`); act and q_target: the policy
    and target critic that the critic targets use. Particles are rolled out in chunks of at
    most `ROLLOUTS_AT_ONCE` rollouts (samples x particles) at a time, to bound memory."""
    chunk = max(1, ROLLOUTS_AT_ONCE // batch.reward.shape[0])
    mc_key, key = jax.random.split(key)
    mc = critic_expansion_particles(
        model, None, act, None, batch, alpha, gamma, mc_steps, particles, mc_key, chunk
    )  # [P, B]
    out = {"mc_mean": mc.mean(0).mean(), "mc_var": mc.var(0).mean()}
    for h, h_key in zip(horizons, jax.random.split(key, len(horizons)), strict=True):
        targets = critic_expansion_particles(
            model, None, act, q_target, batch, alpha, gamma, h, particles, h_key, chunk
        )
        out[f"wasserstein_h{h}"] = wasserstein_1d(mc, targets).mean()
        out[f"target_mean_h{h}"] = targets.mean(0).mean()
        out[f"target_var_h{h}"] = targets.var(0).mean()
    return out

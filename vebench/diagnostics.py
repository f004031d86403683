"""Diagnostics of a run's state at the end of an interval: the learned model's errors and the
target-variance analysis. Functions of `(RunPrograms, TrainState)` for one seed; the model errors
are part of the interval program, the target analysis is its own program (`vebench.train`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import optax

from vebench import expansion as ve
from vebench import replay as rb
from vebench.dynamics import OracleDynamics
from vebench.target_analysis import target_statistics

if TYPE_CHECKING:
    from vebench.programs import RunPrograms, TrainState


def model_error(p: RunPrograms, state: TrainState) -> jax.Array:
    """Held-out one-step MSE of the learned model's mean next observation (NaN without one, or
    without a fitted one: `RunPrograms.fits_model`)."""
    if p.ensemble is None or not p.fits_model:
        return jnp.full((), jnp.nan)
    b = rb.sample_split(state.replay, jax.random.fold_in(state.key, 7), (1024,), holdout=True)
    return p.ensemble.one_step_error(state.model, b.obs, b.action, b.next_obs)


def model_rollout_error(p: RunPrograms, state: TrainState, samples: int = 256) -> jax.Array:
    """H-step open-loop error of the learned model against the oracle (NaN without one).

    From held-out replay states, the oracle and the learned model are rolled H steps with the
    same actions (the current policy's, sampled along the oracle's trajectory); the result is
    the mean squared difference of the observations after H steps, over states whose oracle
    rollout did not terminate. H is the run's horizon.
    """
    H = p.spec.horizon
    if p.ensemble is None or H == 0 or p.env.backend not in ("generalized", "analytic"):
        return jnp.full((), jnp.nan)
    key = jax.random.fold_in(state.key, 13)
    b = rb.sample_split(state.replay, key, (samples,), holdout=True)
    oracle, learned = OracleDynamics(p.env), p.agent.model
    act = p.agent.act_fn(state.agent.policy, state.obs_norm)

    def step(carry, key):
        o_carry, o_obs, l_obs, alive = carry
        act_key, model_key = jax.random.split(key)
        action, _ = act(o_obs, act_key)
        o_carry, o_obs, _, terminated = oracle.step(None, o_carry, action, model_key)
        _, l_obs, _, _ = learned.step(state.model, l_obs, action, model_key)
        return (o_carry, o_obs, l_obs, alive & ~terminated), None

    start = (oracle.start(None, b.obs, b.q, b.qd), b.obs, b.obs, jnp.ones(samples, bool))
    (_, o_obs, l_obs, alive), _ = jax.lax.scan(step, start, jax.random.split(key, H))
    sq = jnp.mean((o_obs - l_obs) ** 2, axis=-1)
    return jnp.sum(jnp.where(alive, sq, 0.0)) / jnp.maximum(alive.sum(), 1)


def target_variance(p: RunPrograms, state: TrainState) -> dict[str, jax.Array]:
    """`target_analysis.target_statistics` on `tv_samples` replay samples with the current
    policy and target critic (the ones the critic's targets use), keys prefixed 'tv_'."""
    spec, agent = p.spec, p.agent
    sample_key, key = jax.random.split(jax.random.fold_in(state.key, 17))
    batch = rb.sample(state.replay, sample_key, spec.tv_samples)
    out = target_statistics(
        p.tv_oracle,
        agent.act_fn(agent.target_policy_params(state.agent), state.obs_norm),
        agent.q_fn(state.agent.target_critic, state.obs_norm),
        batch,
        agent.alpha(state.agent),
        spec.discount,
        spec.tv_horizons,
        spec.tv_particles,
        spec.tv_mc_steps,
        key,
    )
    return {f"tv_{k}": v for k, v in out.items()}


def actor_expansion_signal(p: RunPrograms, state: TrainState, samples: int = 1024):
    """What actor expansion's objective can teach the actor from `samples` replay states, for
    the run's horizon H and model: (alive, grad_norm), the share of H-step rollouts with the
    current policy not past a terminal at step H, and the global norm of the policy gradient of
    the objective without its entropy terms (alpha = 0). Where the reward does not depend on
    the action (InvertedPendulum: 1 per step alive), that gradient flows only through the
    terminal values of the rollouts alive at H, so it is exactly 0 when none is. Scalars []."""
    agent, spec = p.agent, p.spec
    key = jax.random.fold_in(state.key, 23)
    batch = rb.sample(state.replay, key, samples)
    q_fn = agent.q_fn(state.agent.critic, state.obs_norm)
    act = agent.act_fn(state.agent.policy, state.obs_norm)
    roll = ve.rollout(
        agent.model, state.model, act, batch.obs, batch.q, batch.qd, spec.horizon, key
    )

    def objective(policy):
        act = agent.act_fn(policy, state.obs_norm)
        return ve.actor_expansion_objective(
            agent.model, state.model, act, q_fn, batch, 0.0, spec.discount, spec.horizon, 1, key
        )[0]

    return roll.alive_last.mean(), optax.tree.norm(jax.grad(objective)(state.agent.policy))

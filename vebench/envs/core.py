"""The environment interface every part of vebench talks to.

An `Env` is single-environment and pure: batch it with `jax.vmap`. Times are agent steps (one
agent step = `action_repeat` simulator control steps). Episodes end in one of two ways, kept apart
because value targets treat them differently:

- *terminated*: the MDP reached a terminal state; no bootstrap past it.
- *truncated*: the time limit (`max_episode_steps` agent steps) cut the episode; the state is not
  terminal, so targets bootstrap from it, but a multi-step window must not continue past it.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class EnvState:
    """One environment's state.

    sim: the backend's physics state (a Brax ``State`` for Brax environments).
    obs: observation, shape [obs_size].
    t: agent steps since the last reset, int32 scalar.
    """

    sim: Any
    obs: jax.Array
    t: jax.Array


@struct.dataclass
class Transition:
    """What one agent step of the real environment produced (leading axes: any batch).

    obs [obs], action [act], reward [], next_obs [obs], terminated [], truncated [],
    q, qd: physics state at obs; next_q, next_qd: physics state at next_obs (for the oracle),
    behaviour_logp []: log-density of `action` under the policy that took it.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    q: jax.Array
    qd: jax.Array
    next_q: jax.Array
    next_qd: jax.Array
    behaviour_logp: jax.Array


class Env(abc.ABC):
    """A single (unbatched) environment with oracle access to its physics state."""

    name: str
    backend: str
    action_repeat: int
    episode_length: int  # simulator control steps per episode, as in Brax's EpisodeWrapper

    @property
    def max_episode_steps(self) -> int:
        """Agent steps per episode before truncation."""
        return self.episode_length // self.action_repeat

    @property
    @abc.abstractmethod
    def obs_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def action_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def q_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def qd_size(self) -> int: ...

    @abc.abstractmethod
    def reset(self, key: jax.Array) -> EnvState:
        """A fresh episode's initial state."""

    @abc.abstractmethod
    def step(self, state: EnvState, action: jax.Array) -> tuple[EnvState, jax.Array, jax.Array]:
        """One agent step (`action_repeat` control steps, rewards summed, stopping at a terminal).

        action: [action_size] in [-1, 1]. Returns (next_state, reward [], terminated [] bool).
        No reset and no time limit here; differentiable in `action` and the state.
        """

    @abc.abstractmethod
    def physics(self, state: EnvState) -> tuple[jax.Array, jax.Array]:
        """The physics state (q [q_size], qd [qd_size]) that determines the future."""

    @abc.abstractmethod
    def restore(self, q: jax.Array, qd: jax.Array) -> EnvState:
        """The state whose physics is (q, qd), with t = 0: the oracle's entry point."""

    @abc.abstractmethod
    def terminated(self, obs: jax.Array) -> jax.Array:
        """Termination from the observation alone, any leading axes (for learned models)."""


def step_and_reset(
    env: Env, state: EnvState, action: jax.Array, key: jax.Array, behaviour_logp: jax.Array
) -> tuple[EnvState, Transition]:
    """Step the real environment, record the transition, and reset when the episode ended.

    The recorded `next_obs` is the true successor (terminal or last state), never the reset
    observation; the returned state is the reset one when the episode ended.
    """
    q, qd = env.physics(state)
    next_state, reward, terminated = env.step(state, action)
    next_state = next_state.replace(t=state.t + 1)
    truncated = jnp.logical_and(next_state.t >= env.max_episode_steps, ~terminated)
    next_q, next_qd = env.physics(next_state)
    transition = Transition(
        obs=state.obs,
        action=action,
        reward=reward,
        next_obs=next_state.obs,
        terminated=terminated,
        truncated=truncated,
        q=q,
        qd=qd,
        next_q=next_q,
        next_qd=next_qd,
        behaviour_logp=behaviour_logp,
    )
    done = jnp.logical_or(terminated, truncated)
    fresh = env.reset(key)
    next_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, next_state)
    return next_state, transition

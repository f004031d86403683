"""Dynamics models behind one interface: the oracle (the simulator) and the learned ensemble.

A model is rolled out on a batch as ``carry = model.start(params, obs, q, qd)`` then repeatedly
``carry, obs, reward, terminated = model.step(params, carry, action, key)``, with obs [B, O],
q [B, Q], qd [B, Qd], action [B, A]; outputs obs [B, O], reward [B], terminated [B].
``params`` is the learned model's `EnsembleState` (ignored by the oracle). Both models are
differentiable in the action, so actor expansion can backpropagate through them.
"""

from __future__ import annotations

import jax

from vebench.ensemble import Ensemble
from vebench.envs import Env


class OracleDynamics:
    """The environment's own simulator restored from (q, qd): same action repeat, reward and
    termination as the real environment."""

    kind = "oracle"

    def __init__(self, env: Env):
        self.env = env

    def start(self, params, obs: jax.Array, q: jax.Array, qd: jax.Array):
        return jax.vmap(self.env.restore)(q, qd)

    def step(self, params, carry, action: jax.Array, key: jax.Array):
        nxt, reward, terminated = jax.vmap(self.env.step)(carry, action)
        return nxt, nxt.obs, reward, terminated


class LearnedDynamics:
    """The probabilistic ensemble on observations; termination from the env's known function."""

    kind = "learned"

    def __init__(self, env: Env, ensemble: Ensemble):
        self.env = env
        self.ensemble = ensemble

    def start(self, params, obs: jax.Array, q: jax.Array, qd: jax.Array):
        return obs

    def step(self, params, carry, action: jax.Array, key: jax.Array):
        next_obs, reward = self.ensemble.sample(params, carry, action, key)
        return next_obs, next_obs, reward, self.env.terminated(next_obs)

"""A one-dimensional point mass: a cheap, exactly known system for unit tests (not in the study).

Physics: position x, velocity v, force u = action in [-1, 1], time step 0.1 s, semi-implicit Euler:
v' = v + 0.1 u, x' = x + 0.1 v'. Reward -(x'^2) - 0.01 u^2 per control step; terminated when
|x'| > 2.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vebench.envs.core import Env, EnvState

DT = 0.1


class PointMass(Env):
    name = "point_mass"
    backend = "analytic"

    def __init__(self, *, action_repeat: int = 1, episode_length: int = 100):
        self.action_repeat = action_repeat
        self.episode_length = episode_length

    obs_size = 2
    action_size = 1
    q_size = 1
    qd_size = 1

    def reset(self, key: jax.Array) -> EnvState:
        obs = jax.random.uniform(key, (2,), minval=-0.5, maxval=0.5)
        return EnvState(sim=obs, obs=obs, t=jnp.zeros((), jnp.int32))

    def step(self, state: EnvState, action: jax.Array):
        u = jnp.clip(action[0], -1.0, 1.0)

        def control_step(carry, _):
            xv, total, done = carry
            v = xv[1] + DT * u
            x = xv[0] + DT * v
            nxt = jnp.stack([x, v])
            total = total + jnp.where(done, 0.0, -(x**2) - 0.01 * u**2)
            nxt = jnp.where(done, xv, nxt)
            return (nxt, total, done | (jnp.abs(nxt[0]) > 2.0)), None

        (xv, reward, terminated), _ = jax.lax.scan(
            control_step,
            (state.sim, jnp.zeros(()), jnp.zeros((), bool)),
            None,
            length=self.action_repeat,
        )
        return EnvState(sim=xv, obs=xv, t=state.t), reward, terminated

    def physics(self, state: EnvState):
        return state.sim[:1], state.sim[1:]

    def restore(self, q: jax.Array, qd: jax.Array) -> EnvState:
        xv = jnp.concatenate([q, qd])
        return EnvState(sim=xv, obs=xv, t=jnp.zeros((), jnp.int32))

    def terminated(self, obs: jax.Array) -> jax.Array:
        return jnp.abs(obs[..., 0]) > 2.0

"""Brax 0.14 PipelineEnvs behind vebench's `Env` interface, with oracle restore from (q, qd)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from vebench.envs.cartpole import cart_off_track
from vebench.envs.core import Env, EnvState


def _terminated_inverted_pendulum(obs: jax.Array) -> jax.Array:
    return jnp.abs(obs[..., 1]) > 0.2


def _terminated_hopper(obs: jax.Array) -> jax.Array:
    # obs = [torso z, q[2:] (angles), clip(qd, -10, 10)]. Brax also ends the episode when any
    # |q[2:]| or |qd| exceeds 100; the clipped velocities cannot show |qd| > 100, so that rare
    # case is the one the observation cannot reproduce.
    z, angle = obs[..., 0], obs[..., 1]
    healthy = (
        (z > 0.7) & (angle > -0.2) & (angle < 0.2) & jnp.all(jnp.abs(obs[..., 1:]) < 100.0, -1)
    )
    return ~healthy


def _terminated_walker2d(obs: jax.Array) -> jax.Array:
    z, angle = obs[..., 0], obs[..., 1]
    healthy = (z > 0.8) & (z < 2.0) & (angle > -1.0) & (angle < 1.0)
    return ~healthy


def _terminated_never(obs: jax.Array) -> jax.Array:
    return jnp.zeros(obs.shape[:-1], dtype=bool)


def _terminated_hopper_paper(obs: jax.Array) -> jax.Array:
    # The authors' Hopper ends only when the torso is below 0.7 (obs[0] is the torso's z).
    return ~(obs[..., 0] > 0.7)


def _terminated_walker2d_paper(obs: jax.Array) -> jax.Array:
    z = obs[..., 0]
    return ~((z > 0.7) & (z < 2.0))


# (variant, env) -> termination from the observation, as the environment's own step decides it.
TERMINATION_FNS = {
    ("brax", "inverted_pendulum"): _terminated_inverted_pendulum,
    ("brax", "cartpole_swingup"): cart_off_track,
    ("brax", "hopper"): _terminated_hopper,
    ("brax", "walker2d"): _terminated_walker2d,
    ("brax", "halfcheetah"): _terminated_never,
    ("paper", "hopper"): _terminated_hopper_paper,
    ("paper", "walker2d"): _terminated_walker2d_paper,
    ("paper", "halfcheetah"): _terminated_never,
}


class BraxEnv(Env):
    """A Brax PipelineEnv with action repeat and oracle access.

    Variant 'brax': `step` repeats the action `action_repeat` times with Brax's own `step` (so
    reward and termination are exactly the environment's), sums the rewards, and freezes the
    state after a terminal control step, as Brax's EpisodeWrapper does. Variant 'paper': the
    PipelineEnv's own step already lasts `action_repeat` control steps (see `make_env`), so an
    agent step is one Brax step with one reward, as in the authors' code.
    """

    def __init__(
        self,
        name: str,
        brax_env,
        *,
        backend: str,
        variant: str,
        action_repeat: int,
        episode_length: int,
    ):
        self.name = name
        self.backend = backend
        self.action_repeat = action_repeat
        self.episode_length = episode_length
        self._env = brax_env
        self._terminated = TERMINATION_FNS[(variant, name)]
        self._control_steps = 1 if variant == "paper" else action_repeat
        # Each program (prefill, interval, evaluate, the diagnostics) calls the physics several
        # times; jitted, these methods are traced once per signature and reused, not retraced
        # at every call (Hopper's interval program took 17 s of tracing without this). XLA
        # inlines them, so the compiled programs are the same. `BraxEnv.step(env, ...)` is the
        # method without the jit.
        self.step, self.reset, self.restore = (
            jax.jit(self.step),
            jax.jit(self.reset),
            jax.jit(self.restore),
        )

    @functools.cached_property
    def obs_size(self) -> int:
        # Brax's own `observation_size` runs a reset op by op (Hopper: 21 s on 2 quiet CPU
        # cores, in every process that builds the env); its shape is all that is needed.
        return int(jax.eval_shape(self._env.reset, jax.random.PRNGKey(0)).obs.shape[-1])

    @property
    def action_size(self) -> int:
        return int(self._env.action_size)

    @property
    def q_size(self) -> int:
        return int(self._env.sys.q_size())

    @property
    def qd_size(self) -> int:
        return int(self._env.sys.qd_size())

    @property
    def dt(self) -> float:
        """Seconds of simulated time per agent step."""
        return float(self._env.dt) * self._control_steps

    def reset(self, key: jax.Array) -> EnvState:
        sim = self._env.reset(key)
        return EnvState(sim=sim, obs=sim.obs, t=jnp.zeros((), jnp.int32))

    def step(self, state: EnvState, action: jax.Array):
        def control_step(carry, _):
            sim, total, done = carry
            nxt = self._env.step(sim, action)
            total = total + jnp.where(done, 0.0, nxt.reward)
            nxt = jax.tree.map(lambda old, new: jnp.where(done, old, new), sim, nxt)
            return (nxt, total, done | (nxt.done > 0)), None

        start = (
            state.sim.replace(done=jnp.zeros_like(state.sim.done)),
            jnp.zeros(()),
            jnp.zeros((), bool),
        )
        (sim, reward, terminated), _ = jax.lax.scan(
            control_step, start, None, length=self._control_steps
        )
        return EnvState(sim=sim, obs=sim.obs, t=state.t), reward, terminated

    def physics(self, state: EnvState):
        return state.sim.pipeline_state.q, state.sim.pipeline_state.qd

    def restore(self, q: jax.Array, qd: jax.Array) -> EnvState:
        # Brax's reset builds the metrics/info containers each env's step expects; we take that
        # structure (zeroed) and replace the physics. The unused reset physics is dead code to XLA.
        template = self._env.reset(jax.random.PRNGKey(0))
        pipeline_state = self._env.pipeline_init(q, qd)
        obs = self._env._get_obs(pipeline_state)
        sim = template.replace(
            pipeline_state=pipeline_state,
            obs=obs,
            reward=jnp.zeros_like(template.reward),
            done=jnp.zeros_like(template.done),
            metrics=jax.tree.map(jnp.zeros_like, template.metrics),
            info=jax.tree.map(jnp.zeros_like, template.info),
        )
        return EnvState(sim=sim, obs=obs, t=jnp.zeros((), jnp.int32))

    def terminated(self, obs: jax.Array) -> jax.Array:
        return self._terminated(obs)

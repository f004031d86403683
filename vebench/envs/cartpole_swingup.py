"""Cartpole swing-up as a Brax ``PipelineEnv``.

Conventions
-----------
* Generalized coordinates: ``q = [x, theta]``, ``qd = [x_dot, theta_dot]``.
  ``x`` is the cart position along the world x axis (m); ``theta`` is the pole
  angle about the world y axis (rad), ``theta = 0`` is upright and ``theta = pi``
  is hanging down.  The hinge is unlimited, so the pole can rotate full circles.
* Observation, shape ``(5,)``: ``[x, cos(theta), sin(theta), x_dot, theta_dot]``.
* Action, shape ``(1,)``, in ``[-1, 1]``: motor control on the slide joint
  (force = gear * ctrl, gear 10 N).
* One env step is ``env.dt = 0.01`` s (as in dm_control).
* ``done = 1.0`` iff ``|x| > 1`` (see :func:`terminated`).
"""

import jax
from brax import base
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf
from jax import numpy as jnp

from vebench.envs.cartpole import cart_off_track, swingup_reward

# The project's own cartpole model.  Geoms never collide (contype/conaffinity
# 0), neither joint has a range (both unlimited), so the cart can leave
# |x| <= 1 (episode termination) and the pole can swing through full circles.
# The pole's inertia is given explicitly (COM at its middle, Iyy = 0.0094, the
# value of the capsule below) and made isotropic: only Iyy enters the hinge
# dynamics, but the tiny axial inertia a thin capsule would get (1e-4) makes the
# 'spring' backend's joint springs diverge.
_CARTPOLE_XML = """
<mujoco model="vebench_cartpole_swingup">
  <compiler angle="radian" inertiafromgeom="auto"/>
  <option timestep="0.01" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <geom name="track" type="box" pos="0 0 0" size="2 0.01 0.01" rgba="0.5 0.5 0.5 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" damping="5e-4"/>
      <geom name="cart_box" type="box" size="0.2 0.15 0.1" mass="1" rgba="0.7 0.5 0.3 1"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="2e-6"/>
        <inertial pos="0 0 0.5" mass="0.1" diaginertia="0.0094 0.0094 0.0094"/>
        <geom name="pole_rod" type="capsule" fromto="0 0 0 0 0 1" size="0.045"
              rgba="0.3 0.5 0.7 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="slide_motor" joint="slider" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""

# The swing-up reward and the |x| > 1 termination are the same functions as the `paper`
# variant's cart-pole (dm_control's, as the authors'); only the system differs.
terminated = cart_off_track


class CartpoleSwingup(PipelineEnv):
    """Cartpole swing-up: swing the pole up from hanging down and balance it.

    Cart mass 1 kg (box), pole mass 0.1 kg (capsule of length 1 m), slide motor
    gear 10 with ctrl range ``[-1, 1]``, unlimited slide and hinge joints.
    Physics timestep 0.01 s with ``n_frames=1`` (``dt = 0.01``) for
    'generalized'; 0.0025 s x 4 frames (``dt = 0.01``) for 'positional' and
    'spring'.  See the module docstring for the observation/action conventions
    and `vebench.envs.cartpole.swingup_reward` for the reward.
    """

    def __init__(self, backend: str = "generalized", **kwargs):
        sys = mjcf.loads(_CARTPOLE_XML)
        n_frames = 1
        if backend in ("positional", "spring"):
            sys = sys.tree_replace({"opt.timestep": 0.0025})
            n_frames = 4
        kwargs["n_frames"] = kwargs.get("n_frames", n_frames)
        super().__init__(sys=sys, backend=backend, **kwargs)

    def reset(self, rng: jax.Array) -> State:
        """Pole down (``theta = pi``) with N(0, 0.01^2) noise on q and qd."""
        rng_q, rng_qd = jax.random.split(rng)
        q = jnp.array([0.0, jnp.pi]) + 0.01 * jax.random.normal(rng_q, (2,))
        qd = 0.01 * jax.random.normal(rng_qd, (2,))
        pipeline_state = self.pipeline_init(q, qd)
        obs = self._get_obs(pipeline_state)
        reward, done = jnp.zeros(2)
        return State(pipeline_state, obs, reward, done, {}, {})

    def step(self, state: State, action: jax.Array) -> State:
        """One 0.01 s step; ``action`` of shape ``(1,)`` in ``[-1, 1]``."""
        lo = self.sys.actuator.ctrl_range[:, 0]
        hi = self.sys.actuator.ctrl_range[:, 1]
        ctrl = jnp.clip((action + 1.0) * (hi - lo) * 0.5 + lo, lo, hi)
        pipeline_state = self.pipeline_step(state.pipeline_state, ctrl)
        obs = self._get_obs(pipeline_state)
        reward = swingup_reward(obs, ctrl)
        done = terminated(obs).astype(jnp.float32)
        return state.replace(pipeline_state=pipeline_state, obs=obs, reward=reward, done=done)

    @property
    def action_size(self) -> int:
        return 1

    def _get_obs(self, pipeline_state: base.State) -> jax.Array:
        """``[x, cos(theta), sin(theta), x_dot, theta_dot]``, shape ``(5,)``."""
        x, theta = pipeline_state.q[0], pipeline_state.q[1]
        x_dot, theta_dot = pipeline_state.qd[0], pipeline_state.qd[1]
        return jnp.stack([x, jnp.cos(theta), jnp.sin(theta), x_dot, theta_dot])

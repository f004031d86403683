"""The authors' cart-pole system (InvertedPendulum and Cartpole SwingUp, variant 'paper').

The paper's InvertedPendulum and Cartpole share one legacy-Brax system (their
``brax/brax/envs/inverted_pendulum.py``, ``_SYSTEM_CONFIG``): a cart of mass 10.471975 kg on a
frictionless track, pushed by a thruster of strength 100 N (force = 100 * action), and a pole of
mass 5.0185914 kg hinged to it, its centre of mass 0.3 m from the hinge, with legacy Brax's
default inertia of 1 kg m^2 about its centre of mass (the config gives none; Brax then sets
(1, 1, 1)). Gravity 9.81 m/s^2, no damping, no joint limit. Their simulator steps 0.005 s
substeps (dt 0.04 s, 8 substeps, both multiplied by the action repeat), so one agent step is
32 substeps (0.16 s) on InvertedPendulum and 16 (0.08 s) on Cartpole, with ONE reward per agent
step computed on its end state.

With two degrees of freedom the equations of motion are closed form, so this module integrates
them directly (semi-implicit Euler per 0.005 s substep, the integrator of Brax's ``generalized``
pipeline): a step is a few dozen floating-point operations, the simulator is exactly a function
of (q, qd) (what the oracle restores), and it is differentiable. `mjcf()` writes the same system
for Brax 0.14, and tests/test_envs.py checks that Brax's ``generalized`` pipeline steps it to
the same state.

Coordinates: q = [x, theta], qd = [x_dot, theta_dot]; theta = 0 is upright, pi hanging down.
Observation (5,): [x, cos(theta), sin(theta), x_dot, theta_dot], as the authors' feature
transform. Action (1,) in [-1, 1].

Equations (M cart, m pole, r hinge-to-centre, I pole inertia about its centre, F = 100 u):
    (M + m) x'' + m r cos(theta) theta'' - m r sin(theta) theta'^2 = F
    m r cos(theta) x'' + (I + m r^2) theta'' - m g r sin(theta) = 0
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from vebench.envs.core import Env, EnvState

CART_MASS = 10.471975
POLE_MASS = 5.0185914
POLE_COM = 0.3  # hinge to the pole's centre of mass (their joint child_offset)
POLE_INERTIA = 1.0  # about the centre of mass: legacy Brax's default (1, 1, 1)
THRUSTER = 100.0  # N per unit action
GRAVITY = 9.81
SUBSTEP_S = 0.005  # their dt 0.04 s / 8 substeps
CART_HEIGHT = 0.1  # their termination uses the pole height cos(theta) * 0.3 + 0.1
X_LIMIT = 1.0  # Cartpole: done when |x| > 1


def accelerations(q: jax.Array, qd: jax.Array, force: jax.Array) -> jax.Array:
    """(x'', theta'') of the cart-pole at q [2], qd [2] under a cart force [] (newtons)."""
    M, m, r, g = CART_MASS, POLE_MASS, POLE_COM, GRAVITY
    inertia = POLE_INERTIA + m * r**2
    s, c = jnp.sin(q[1]), jnp.cos(q[1])
    b_x = force + m * r * s * qd[1] ** 2
    b_theta = m * g * r * s
    det = (M + m) * inertia - (m * r * c) ** 2
    x_acc = (inertia * b_x - m * r * c * b_theta) / det
    theta_acc = ((M + m) * b_theta - m * r * c * b_x) / det
    return jnp.stack([x_acc, theta_acc])


def substep(q: jax.Array, qd: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
    """One 0.005 s semi-implicit Euler step: qd' = qd + h a(q, qd), q' = q + h qd'."""
    force = THRUSTER * jnp.clip(action[0], -1.0, 1.0)
    qd = qd + SUBSTEP_S * accelerations(q, qd, force)
    return q + SUBSTEP_S * qd, qd


def observe(q: jax.Array, qd: jax.Array) -> jax.Array:
    """[x, cos(theta), sin(theta), x_dot, theta_dot], shape (5,)."""
    return jnp.stack([q[0], jnp.cos(q[1]), jnp.sin(q[1]), qd[0], qd[1]])


def pendulum_down(obs: jax.Array) -> jax.Array:
    """InvertedPendulum's termination: the pole's height cos(theta) 0.3 + 0.1 is not above 0.2
    (alive while cos(theta) > 1/3, |theta| < 1.23 rad). obs [..., 5] -> bool [...]."""
    return ~(obs[..., 1] * POLE_COM + CART_HEIGHT > 0.2)


def cart_off_track(obs: jax.Array) -> jax.Array:
    """Cartpole's termination: |x| > 1. obs [..., 5] -> bool [...]."""
    return jnp.abs(obs[..., 0]) > X_LIMIT


def tolerance(x, margin, value_at_margin=0.1, sigmoid="gaussian"):
    """dm_control's tolerance with bounds (0, 0): 1 at x = 0, `value_at_margin` at |x| = margin.

    gaussian: exp(-0.5 (d s)^2), s = sqrt(-2 ln v); quadratic: max(1 - (d s)^2, 0),
    s = sqrt(1 - v); d = x / margin, v = value_at_margin.
    """
    d = x / margin
    if sigmoid == "gaussian":
        return jnp.exp(-0.5 * (d * jnp.sqrt(-2.0 * jnp.log(value_at_margin))) ** 2)
    if sigmoid == "quadratic":
        scaled = d * jnp.sqrt(1.0 - value_at_margin)
        return jnp.where(jnp.abs(scaled) < 1.0, 1.0 - scaled**2, 0.0)
    raise ValueError(f"unknown sigmoid {sigmoid!r}; allowed: gaussian, quadratic")


def swingup_reward(obs: jax.Array, action: jax.Array) -> jax.Array:
    """The authors' swing-up reward: upright * small_control * small_velocity * centered, with
    upright = (cos + 1) / 2, centered = (1 + tol(x, 2)) / 2, small_control = (4 +
    tol_quadratic(u, 1, 0)) / 5, small_velocity = (1 + tol(theta_dot, 5)) / 2. obs [..., 5],
    action [..., 1] -> [...]."""
    upright = (obs[..., 1] + 1.0) / 2.0
    centered = (1.0 + tolerance(obs[..., 0], margin=2.0)) / 2.0
    small_control = (
        4.0 + tolerance(action[..., 0], margin=1.0, value_at_margin=0.0, sigmoid="quadratic")
    ) / 5.0
    small_velocity = (1.0 + tolerance(obs[..., 4], margin=5.0)) / 2.0
    return upright * small_control * small_velocity * centered


@dataclasses.dataclass(frozen=True)
class Task:
    """What makes InvertedPendulum and Cartpole different on the same system."""

    name: str
    start_angle: float  # theta at reset, before the uniform(-0.01, 0.01) noise
    terminated: object  # obs [..., 5] -> bool [...]
    reward: object  # (obs [..., 5], action [..., 1]) -> [...]


TASKS = {
    "inverted_pendulum": Task(
        "inverted_pendulum", 0.0, pendulum_down, lambda obs, action: jnp.ones(obs.shape[:-1])
    ),
    "cartpole_swingup": Task("cartpole_swingup", float(jnp.pi), cart_off_track, swingup_reward),
}


class CartPole(Env):
    """InvertedPendulum or Cartpole SwingUp on the authors' cart-pole (variant 'paper').

    One agent step integrates `action_repeat` x 8 substeps of 0.005 s with the action held, then
    computes one reward and the termination on the end state, as the authors' simulator with
    dt and substeps multiplied by the action repeat does. Reset: cart at rest at x = 0, pole at
    the task's start angle plus uniform(-0.01, 0.01), its angular velocity uniform(-0.01, 0.01).
    """

    backend = "analytic"
    obs_size = 5
    action_size = 1
    q_size = 2
    qd_size = 2
    SUBSTEPS_PER_REPEAT = 8

    def __init__(self, task: str, *, action_repeat: int, episode_length: int):
        self.task = TASKS[task]
        self.name = task
        self.action_repeat = action_repeat
        self.episode_length = episode_length

    @property
    def substeps(self) -> int:
        """0.005 s substeps per agent step."""
        return self.SUBSTEPS_PER_REPEAT * self.action_repeat

    @property
    def dt(self) -> float:
        """Seconds of simulated time per agent step."""
        return SUBSTEP_S * self.substeps

    def reset(self, key: jax.Array) -> EnvState:
        angle_key, velocity_key = jax.random.split(key)
        theta = self.task.start_angle + jax.random.uniform(angle_key, (), minval=-0.01, maxval=0.01)
        theta_dot = jax.random.uniform(velocity_key, (), minval=-0.01, maxval=0.01)
        return self.restore(jnp.stack([0.0, theta]), jnp.stack([0.0, theta_dot]))

    def step(self, state: EnvState, action: jax.Array):
        q, qd = state.sim

        def one(carry, _):
            return substep(*carry, action), None

        (q, qd), _ = jax.lax.scan(one, (q, qd), None, length=self.substeps)
        obs = observe(q, qd)
        reward = self.task.reward(obs, action)
        return EnvState(sim=(q, qd), obs=obs, t=state.t), reward, self.task.terminated(obs)

    def physics(self, state: EnvState):
        return state.sim

    def restore(self, q: jax.Array, qd: jax.Array) -> EnvState:
        q, qd = jnp.asarray(q, jnp.float32), jnp.asarray(qd, jnp.float32)
        return EnvState(sim=(q, qd), obs=observe(q, qd), t=jnp.zeros((), jnp.int32))

    def terminated(self, obs: jax.Array) -> jax.Array:
        return self.task.terminated(obs)


def mjcf() -> str:
    """The same cart-pole as MJCF for Brax 0.14 (a slider and an unlimited hinge, no contacts),
    used by the tests to check the closed-form dynamics against Brax's `generalized` pipeline."""
    inertia = f"{POLE_INERTIA} {POLE_INERTIA} {POLE_INERTIA}"
    return f"""
<mujoco model="vebench_paper_cartpole">
  <compiler angle="radian"/>
  <option timestep="{SUBSTEP_S}" gravity="0 0 -{GRAVITY}"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="cart" pos="0 0 {CART_HEIGHT}">
      <joint name="slider" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="{CART_MASS}" diaginertia="1 1 1"/>
      <geom name="cart" type="capsule" size="0.1 0.2" euler="0 1.5707963 0"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 {POLE_COM}" mass="{POLE_MASS}" diaginertia="{inertia}"/>
        <geom name="pole" type="capsule" fromto="0 0 -0.049 0 0 0.649" size="0.049"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor name="thruster" joint="slider" gear="{THRUSTER}"/></actuator>
</mujoco>
"""

"""Environment registry: the five environments of the study in two variants, and `make_env`.

Budgets come from the paper's hyperparameter table (``shared/reference/hyperparameters.csv``):
``steps`` are agent steps per run, ``episode_length`` is counted in simulator control steps as
the authors' (and Brax's) ``EpisodeWrapper`` does, so an episode is ``episode_length //
action_repeat`` agent steps (InvertedPendulum: 1000 / 4 = 250).

Variants (a `RunSpec` field, part of the run id; reports never pool them):

- ``paper`` (the default): each environment as the paper's authors ran it (their repository
  ``danielpalen/value_expansion``, legacy Brax). One agent step is ONE simulator step of
  ``action_repeat`` times the control duration, with one reward computed on it (their
  ``EpisodeWrapper`` multiplies ``dt`` and ``substeps`` by the repeat). InvertedPendulum and
  Cartpole are their cart-pole system, integrated in closed form (`vebench.envs.cartpole`,
  backend ``analytic``, checked against Brax's ``generalized`` pipeline). Hopper, Walker2d and
  HalfCheetah are Brax 0.14's models (their legacy-Brax bodies cannot be rebuilt in Brax 0.14)
  with the authors' agent-step duration, termination rules and reward (`PAPER_BRAX_KWARGS`).
- ``brax``: Brax 0.14's standard environments as they are (control steps of Brax's own
  duration, rewards summed over the action repeat), plus vebench's own Cartpole SwingUp MJCF.

The physics backend of the Brax environments is ``generalized``: the only Brax backend whose
state is determined by the joint coordinates (q, qd), so the only one for which the oracle (the
simulator restored from stored (q, qd)) reproduces the real step. ``spring`` and ``positional``
integrate maximal coordinates with soft joints that drift from any (q, qd) (Hopper restored and
stepped: off by up to 0.37 and 0.67 after 5 random steps, measured); a model-free run may still
choose them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io

from vebench.envs.core import Env, EnvState, Transition


@dataclasses.dataclass(frozen=True)
class EnvDefaults:
    """Per-environment settings of the study; a run may override any of them."""

    steps: int
    num_envs: int
    min_replay: int
    batch_size: int
    discount: float
    action_repeat: int
    episode_length: int
    seeds: int


ENV_DEFAULTS: dict[str, EnvDefaults] = {
    "inverted_pendulum": EnvDefaults(10_000, 1, 512, 256, 0.95, 4, 1000, 9),
    "cartpole_swingup": EnvDefaults(100_000, 1, 512, 256, 0.99, 2, 1000, 9),
    # The paper's 10^6 steps, rounded down to whole collection steps of 128 environments.
    "hopper": EnvDefaults(999_936, 128, 65_536, 256, 0.99, 2, 1000, 9),
    "walker2d": EnvDefaults(999_936, 128, 65_536, 256, 0.99, 2, 1000, 9),
    "halfcheetah": EnvDefaults(999_936, 128, 65_536, 512, 0.95, 1, 1000, 9),
    # A cheap 1-D system for unit tests; not part of the study.
    "point_mass": EnvDefaults(2_000, 1, 256, 64, 0.9, 1, 100, 1),
}

ENV_NAMES = tuple(ENV_DEFAULTS)
VARIANTS = ("paper", "brax")
BRAX_BACKENDS = ("generalized", "positional", "spring")
CARTPOLE_ENVS = ("inverted_pendulum", "cartpole_swingup")

# The authors' simulator step per control step (before the action repeat), seconds: their
# `_SYSTEM_CONFIG` dt of each environment. One agent step lasts this times `action_repeat`.
PAPER_CONTROL_DT = {
    "inverted_pendulum": 0.04,
    "cartpole_swingup": 0.04,
    "hopper": 0.02,
    "walker2d": 0.02,
    "halfcheetah": 0.05,
}

# Brax 0.14 constructor arguments that give the authors' termination rules: Hopper ends only
# when the torso is below 0.7 (their TODO for an angle range was never done), Walker2d when the
# torso leaves (0.7, 2.0); HalfCheetah never ends. Rewards (forward velocity + 1 - 1e-3 |a|^2;
# HalfCheetah forward velocity - 0.1 |a|^2) are Brax's defaults and the authors' alike.
INF = float("inf")
PAPER_BRAX_KWARGS = {
    "hopper": dict(
        healthy_z_range=(0.7, INF), healthy_angle_range=(-INF, INF), healthy_state_range=(-INF, INF)
    ),
    "walker2d": dict(healthy_z_range=(0.7, 2.0), healthy_angle_range=(-INF, INF)),
    "halfcheetah": {},
}


def allowed_backends(name: str, variant: str) -> tuple[str, ...]:
    """The physics backends `name` runs on in `variant`; the first is the default."""
    if name == "point_mass" or (variant == "paper" and name in CARTPOLE_ENVS):
        return ("analytic",)
    return BRAX_BACKENDS


def default_backend(name: str, variant: str) -> str:
    return allowed_backends(name, variant)[0]


def oracle_capable(backend: str) -> bool:
    """Whether the simulator on `backend` is a function of (q, qd), as the oracle needs."""
    return backend in ("generalized", "analytic")


def _import_brax_quietly() -> None:
    """Import brax; MuJoCo's MJX prints 'Failed to import warp' to stdout on import when the
    optional GPU backend is absent, which is not news to a user: silenced here, once."""
    with contextlib.redirect_stdout(io.StringIO()):
        import brax.envs  # noqa: F401


def _brax_env(name: str, backend: str, variant: str, action_repeat: int):
    """The underlying Brax PipelineEnv of `name`.

    On ``generalized`` the mass matrix is inverted exactly at every step. Brax's default refines
    an approximate inverse carried over from the previous step (10 to 20 iterations), which makes
    a step depend on the history, not only on (q, qd): Walker2d restored from (q, qd) then
    departs from the carried state by up to 10 in one step. The exact inverse makes the
    simulator a function of (q, qd), as the oracle requires.

    Variant 'paper': the environment's `n_frames` makes one env step last the authors' control
    dt times `action_repeat` (Hopper: 20 x 0.002 s = 0.04 s).
    """
    _import_brax_quietly()
    if name == "cartpole_swingup":
        from vebench.envs.cartpole_swingup import CartpoleSwingup

        env = CartpoleSwingup(backend=backend)
    else:
        from brax import envs as brax_envs

        kwargs = PAPER_BRAX_KWARGS[name] if variant == "paper" else {}
        env = brax_envs.get_environment(name, backend=backend, **kwargs)
        if variant == "paper":
            n_frames = round(PAPER_CONTROL_DT[name] * action_repeat / float(env.sys.opt.timestep))
            env = brax_envs.get_environment(name, backend=backend, n_frames=n_frames, **kwargs)
    if backend == "generalized":
        env.sys = env.sys.replace(matrix_inv_iterations=0)
    return env


def make_env(
    name: str,
    *,
    variant: str = "paper",
    backend: str | None = None,
    action_repeat: int | None = None,
    episode_length: int | None = None,
) -> Env:
    """The environment `name` in `variant`, wrapped for vebench (action repeat, episode limit,
    oracle access)."""
    if name not in ENV_DEFAULTS:
        raise ValueError(f"unknown environment {name!r}; allowed: {', '.join(ENV_NAMES)}")
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    defaults = ENV_DEFAULTS[name]
    backend = backend or default_backend(name, variant)
    if backend not in allowed_backends(name, variant):
        raise ValueError(
            f"backend {backend!r} is not available for {name} ({variant}); "
            f"allowed: {', '.join(allowed_backends(name, variant))}"
        )
    action_repeat = action_repeat or defaults.action_repeat
    episode_length = episode_length or defaults.episode_length
    if name == "point_mass":
        from vebench.envs.point_mass import PointMass

        return PointMass(action_repeat=action_repeat, episode_length=episode_length)
    if variant == "paper" and name in CARTPOLE_ENVS:
        from vebench.envs.cartpole import CartPole

        return CartPole(name, action_repeat=action_repeat, episode_length=episode_length)
    from vebench.envs.brax_env import BraxEnv

    return BraxEnv(
        name,
        _brax_env(name, backend, variant, action_repeat),
        backend=backend,
        variant=variant,
        action_repeat=action_repeat,
        episode_length=episode_length,
    )


__all__ = [
    "ENV_DEFAULTS",
    "ENV_NAMES",
    "VARIANTS",
    "BRAX_BACKENDS",
    "EnvDefaults",
    "Env",
    "EnvState",
    "Transition",
    "make_env",
    "allowed_backends",
    "default_backend",
    "oracle_capable",
]

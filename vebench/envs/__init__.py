"""Environment registry: the five environments of the study, their defaults, and `make_env`.

Defaults come from the paper's hyperparameter table (``shared/reference/hyperparameters.csv``):
``steps`` are agent steps (after action repeat) per run, ``episode_length`` is counted in
simulator control steps as Brax's ``EpisodeWrapper`` does (so an InvertedPendulum episode is
1000 / 4 = 250 agent steps, rewards summed over the repeat, maximum return 1000).

The physics backend of each environment is chosen here, once, and recorded with every run:
``generalized`` for the two cart-pole systems (cheap, exact joint-space dynamics) and
``spring`` for the contact-rich locomotion tasks (several-fold faster than ``generalized`` on a CPU,
and the impulse-based contact model of the original Brax that the paper used).
"""

from __future__ import annotations

import dataclasses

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
    backend: str


ENV_DEFAULTS: dict[str, EnvDefaults] = {
    "inverted_pendulum": EnvDefaults(10_000, 1, 512, 256, 0.95, 4, 1000, 9, "generalized"),
    "cartpole_swingup": EnvDefaults(100_000, 1, 512, 256, 0.99, 2, 1000, 9, "generalized"),
    "hopper": EnvDefaults(1_000_000, 128, 65_536, 256, 0.99, 2, 1000, 9, "spring"),
    "walker2d": EnvDefaults(1_000_000, 128, 65_536, 256, 0.99, 2, 1000, 9, "spring"),
    "halfcheetah": EnvDefaults(1_000_000, 128, 65_536, 512, 0.95, 1, 1000, 9, "spring"),
    # A cheap 1-D system for unit tests; not part of the study.
    "point_mass": EnvDefaults(2_000, 1, 256, 64, 0.9, 1, 100, 1, "analytic"),
}

ENV_NAMES = tuple(ENV_DEFAULTS)
BACKENDS = ("generalized", "positional", "spring")


def _brax_env(name: str, backend: str):
    """Build the underlying Brax PipelineEnv for ``name`` on ``backend``."""
    if name == "cartpole_swingup":
        from vebench.envs.cartpole_swingup import CartpoleSwingup

        return CartpoleSwingup(backend=backend)
    from brax import envs as brax_envs

    return brax_envs.get_environment(name, backend=backend)


def make_env(name: str, *, backend: str | None = None, action_repeat: int | None = None,
             episode_length: int | None = None) -> Env:
    """The environment ``name`` wrapped for vebench (action repeat, episode limit, oracle access)."""
    if name not in ENV_DEFAULTS:
        raise ValueError(f"unknown environment {name!r}; allowed: {', '.join(ENV_NAMES)}")
    defaults = ENV_DEFAULTS[name]
    backend = backend or defaults.backend
    action_repeat = action_repeat or defaults.action_repeat
    episode_length = episode_length or defaults.episode_length
    if name == "point_mass":
        from vebench.envs.point_mass import PointMass

        return PointMass(action_repeat=action_repeat, episode_length=episode_length)
    from vebench.envs.brax_env import BraxEnv

    return BraxEnv(name, _brax_env(name, backend), backend=backend,
                   action_repeat=action_repeat, episode_length=episode_length)


__all__ = ["ENV_DEFAULTS", "ENV_NAMES", "BACKENDS", "EnvDefaults", "Env", "EnvState",
           "Transition", "make_env"]

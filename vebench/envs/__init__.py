"""Environment registry: the five environments of the study, their defaults, and `make_env`.

Defaults come from the paper's hyperparameter table (``shared/reference/hyperparameters.csv``):
``steps`` are agent steps (after action repeat) per run, ``episode_length`` is counted in
simulator control steps as Brax's ``EpisodeWrapper`` does (so an InvertedPendulum episode is
1000 / 4 = 250 agent steps, rewards summed over the repeat, maximum return 1000).

The physics backend of each environment is chosen here, once, and recorded with every run. It is
``generalized`` for all five: it is the only Brax backend whose state is determined by the joint
coordinates (q, qd), so it is the only one for which the oracle (the simulator restored from stored
(q, qd)) reproduces the real environment's step. ``spring`` and ``positional`` are several-fold
faster for the contact tasks on a CPU (Hopper at batch 256: about 3 ms and 11 ms per step against
26 ms), but they integrate maximal coordinates with soft joints, which drift from any (q, qd):
restored and stepped, Hopper's next observation differs from the real one by up to 0.37 (spring)
and 0.67 (positional) after 5 random steps (measured; see tests/test_envs.py for the check that
``generalized`` passes). A run may still choose another backend with model-free methods.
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
    "hopper": EnvDefaults(1_000_000, 128, 65_536, 256, 0.99, 2, 1000, 9, "generalized"),
    "walker2d": EnvDefaults(1_000_000, 128, 65_536, 256, 0.99, 2, 1000, 9, "generalized"),
    "halfcheetah": EnvDefaults(1_000_000, 128, 65_536, 512, 0.95, 1, 1000, 9, "generalized"),
    # A cheap 1-D system for unit tests; not part of the study.
    "point_mass": EnvDefaults(2_000, 1, 256, 64, 0.9, 1, 100, 1, "analytic"),
}

ENV_NAMES = tuple(ENV_DEFAULTS)
BACKENDS = ("generalized", "positional", "spring")


def _brax_env(name: str, backend: str):
    """Build the underlying Brax PipelineEnv for ``name`` on ``backend``.

    On ``generalized`` the mass matrix is inverted exactly at every step. Brax's default refines
    an approximate inverse carried over from the previous step (10 to 20 iterations), which makes
    a step depend on the history, not only on (q, qd): Walker2d restored from (q, qd) then
    departs from the carried state by up to 10 in one step. The exact inverse makes the
    simulator a function of (q, qd), as the oracle requires.
    """
    if name == "cartpole_swingup":
        from vebench.envs.cartpole_swingup import CartpoleSwingup

        env = CartpoleSwingup(backend=backend)
    else:
        from brax import envs as brax_envs

        env = brax_envs.get_environment(name, backend=backend)
    if backend == "generalized":
        env.sys = env.sys.replace(matrix_inv_iterations=0)
    return env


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

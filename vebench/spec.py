"""`RunSpec`: every knob of one training run, validated, with per-environment defaults resolved.

A spec with ``None`` fields is *partial*; `resolve` fills them from the environment's defaults
(the paper's hyperparameter table). The resolved spec plus the seed determine a run completely, and
`run_id` is a stable hash of exactly that.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from typing import Any

from vebench.envs import (
    ENV_DEFAULTS,
    ENV_NAMES,
    VARIANTS,
    allowed_backends,
    default_backend,
    oracle_capable,
)
from vebench.model_schedule import SCHEDULE_NAMES

AGENTS = ("sac", "ddpg")
MAX_STEPS = 2**31 - 1  # env steps are counted in int32
MAX_PARTICLES = 100_000
MAX_EVALS = 10_000
EXPANSIONS = ("none", "critic", "actor", "retrace")
MODELS = ("none", "oracle", "learned")


class SpecError(ValueError):
    """A run specification that cannot run; the message names the bad value and what is allowed."""


@dataclasses.dataclass(frozen=True)
class Budget:
    """prefill_iters: collection steps of uniform actions before training; interval_iters: the
    training collection steps of each evaluation interval; replay_rows: the replay's capacity in
    collection steps (rows of num_envs transitions)."""

    prefill_iters: int
    interval_iters: tuple[int, ...]
    replay_rows: int


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One training run (all seeds of a seed group share it).

    env, agent ('sac' | 'ddpg'), expansion ('none' | 'critic' | 'actor' | 'retrace'),
    model ('none' | 'oracle' | 'learned'; 'none' for model-free runs), horizon H >= 0 (model
    steps for CE/AE, extra replay steps for Retrace), particles P >= 1 (targets averaged).
    Budget and environment fields default to the environment's row of the paper's table.
    variant ('paper' | 'brax') picks the environment as the paper's authors ran it or Brax 0.14's
    standard one (`vebench.envs`); model_schedule names how much the learned model trains
    (`vebench.model_schedule`).
    """

    env: str = "inverted_pendulum"
    variant: str = "paper"
    agent: str = "sac"
    expansion: str = "none"
    model: str = "none"
    horizon: int = 0
    particles: int = 1
    # Budget and environment settings (None: the environment's default).
    steps: int | None = None
    num_envs: int | None = None
    min_replay: int | None = None
    batch_size: int | None = None
    discount: float | None = None
    action_repeat: int | None = None
    episode_length: int | None = None
    backend: str | None = None
    replay_size: int = 1_000_000
    evals: int = 10  # evaluation points over the run
    eval_episodes: int = 128  # parallel evaluation episodes
    profile_phases: bool = False  # time collection / model fitting / updates apart (costs compiles)
    # Agent.
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 5e-5
    init_alpha: float = 1.0
    target_entropy_scale: float = -0.5  # target entropy = scale * |A|
    tau: float = 0.005
    hidden: tuple[int, ...] = (256, 256)
    ddpg_noise: float = 0.1
    retrace_lambda: float = 1.0
    # Learned model.
    ensemble_size: int = 5
    model_hidden: tuple[int, ...] = (256, 256, 256, 256)
    model_batch_size: int = 256
    model_schedule: str = "paper"
    # Target-distribution analysis at every evaluation (suite target-variance; off when empty):
    # for tv_samples replay samples, tv_particles particles of the H-step target for each H in
    # tv_horizons and of a tv_mc_steps-step Monte-Carlo return, with the oracle.
    tv_horizons: tuple[int, ...] = ()
    tv_particles: int = 100
    tv_samples: int = 10_000
    tv_mc_steps: int = 300

    def resolve(self) -> RunSpec:
        """Normalise H = 0 (`plain_at_h0`), fill environment defaults, then validate; raises
        `SpecError`."""
        if self.env not in ENV_DEFAULTS:
            raise SpecError(f"unknown environment {self.env!r}; allowed: {', '.join(ENV_NAMES)}")
        if self.variant not in VARIANTS:
            raise SpecError(f"unknown variant {self.variant!r}; allowed: {', '.join(VARIANTS)}")
        d = ENV_DEFAULTS[self.env]
        filled = {
            f: getattr(d, f)
            for f in (
                "steps",
                "num_envs",
                "min_replay",
                "batch_size",
                "discount",
                "action_repeat",
                "episode_length",
            )
            if getattr(self, f) is None
        }
        if self.backend is None:
            filled["backend"] = default_backend(self.env, self.variant)
        spec = dataclasses.replace(self, **filled)
        spec.validate()  # what was asked for, then what will run
        spec = plain_at_h0(spec)
        spec.validate()
        return spec

    def validate(self) -> None:
        """Raise `SpecError` naming the first bad value and what is allowed."""
        choice = {"agent": AGENTS, "expansion": EXPANSIONS, "model": MODELS}
        for name, allowed in choice.items():
            if getattr(self, name) not in allowed:
                raise SpecError(
                    f"unknown {name} {getattr(self, name)!r}; allowed: {', '.join(allowed)}"
                )
        if self.env not in ENV_DEFAULTS:
            raise SpecError(f"unknown environment {self.env!r}; allowed: {', '.join(ENV_NAMES)}")
        if self.variant not in VARIANTS:
            raise SpecError(f"unknown variant {self.variant!r}; allowed: {', '.join(VARIANTS)}")
        if self.model_schedule not in SCHEDULE_NAMES:
            raise SpecError(
                f"unknown model_schedule {self.model_schedule!r}; allowed: "
                f"{', '.join(SCHEDULE_NAMES)}"
            )
        if self.horizon < 0:
            raise SpecError(f"horizon must be >= 0, got {self.horizon}")
        if self.particles < 1:
            raise SpecError(f"particles must be >= 1, got {self.particles}")
        for name in (
            "steps",
            "num_envs",
            "min_replay",
            "batch_size",
            "action_repeat",
            "episode_length",
            "replay_size",
            "evals",
            "eval_episodes",
            "ensemble_size",
            "model_batch_size",
            "tv_samples",
            "tv_mc_steps",
        ):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise SpecError(f"{name} must be a positive integer, got {value}")
        if self.discount is not None and not 0.0 <= self.discount < 1.0:
            raise SpecError(f"discount must be in [0, 1), got {self.discount}")
        backends = allowed_backends(self.env, self.variant)
        if self.backend is not None and self.backend not in backends:
            raise SpecError(
                f"backend {self.backend!r} is not available for {self.env} "
                f"(variant {self.variant}); allowed: {', '.join(backends)}"
            )
        model_based = self.expansion in ("critic", "actor")
        if model_based and self.model == "none":
            raise SpecError(f"expansion {self.expansion!r} needs a model; allowed: oracle, learned")
        if not model_based and self.model != "none":
            raise SpecError(
                f"expansion {self.expansion!r} uses no model, got model "
                f"{self.model!r}; allowed: none"
            )
        oracle_backend = self.backend is None or oracle_capable(self.backend)
        if self.model == "oracle" and not oracle_backend:
            raise SpecError(
                f"the oracle needs backend 'generalized' (its state is (q, qd)); "
                f"got backend {self.backend!r}"
            )
        if self.tv_horizons:
            if any(h < 0 for h in self.tv_horizons) or len(set(self.tv_horizons)) != len(
                self.tv_horizons
            ):
                raise SpecError(
                    f"tv_horizons must be distinct horizons >= 0, got {list(self.tv_horizons)}"
                )
            if self.tv_particles < 2:
                raise SpecError(
                    f"tv_particles must be >= 2 (a variance needs two), got {self.tv_particles}"
                )
            if not oracle_backend:
                raise SpecError(
                    f"the target analysis rolls out the oracle, which needs backend "
                    f"'generalized'; got backend {self.backend!r}"
                )
        if self.expansion == "none" and self.horizon != 0:
            raise SpecError(
                f"expansion 'none' needs horizon 0, got {self.horizon}; "
                "use critic, actor or retrace for H > 0"
            )
        for name, limit in (
            ("steps", MAX_STEPS),
            ("particles", MAX_PARTICLES),
            ("evals", MAX_EVALS),
        ):
            value = getattr(self, name)
            if value is not None and value > limit:
                raise SpecError(f"{name} must be at most {limit:,}, got {value:,}")
        if self.steps is not None and self.min_replay is not None and self.num_envs is not None:
            self._validate_budget()
            if self.min_replay // self.num_envs < self.horizon + 1:
                raise SpecError(
                    f"min_replay ({self.min_replay}) too small for windows of "
                    f"horizon {self.horizon} with {self.num_envs} envs"
                )
        if self.batch_size is not None:
            self._validate_memory()

    def _validate_budget(self) -> None:
        """The budget is exact: min_replay and steps are whole collection steps of num_envs
        environments, and every evaluation interval trains at least one of them."""
        E = self.num_envs
        for name in ("min_replay", "steps"):
            value = getattr(self, name)
            if value % E:
                lo, hi = value // E * E, (value // E + 1) * E
                raise SpecError(
                    f"{name} ({value:,}) must be a multiple of num_envs ({E}); "
                    f"allowed: e.g. {lo:,} or {hi:,}"
                )
        if self.min_replay >= self.steps:
            raise SpecError(f"min_replay ({self.min_replay}) must be below steps ({self.steps})")
        iterations = (self.steps - self.min_replay) // E
        if self.evals > iterations:
            raise SpecError(
                f"evals ({self.evals}) more than the {iterations} collection steps "
                f"after the prefill; allowed: evals <= {iterations}"
            )

    def _validate_memory(self) -> None:
        """Refuse a target computation that cannot fit in this machine's memory (an estimate:
        batch x particles x rollout steps x the bytes of one simulator state, three times for
        the backward pass and XLA's buffers)."""
        steps = max(self.horizon, 1)
        state_bytes = 4_096 if self.env in ("hopper", "walker2d", "halfcheetah") else 256
        need = 3 * self.batch_size * self.particles * steps * state_bytes
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        if need > have:
            raise SpecError(
                f"particles ({self.particles:,}) x batch_size ({self.batch_size}) x "
                f"horizon needs about {need / 2**30:,.0f} GiB for the targets; this "
                f"machine has {have / 2**30:.0f} GiB; allowed: fewer particles"
            )

    def budget(self) -> Budget:
        """The run's collection schedule (the spec resolved): the one place the trainer and the
        model schedule's counts take it from."""
        E = self.num_envs
        prefill = math.ceil(self.min_replay / E)
        # Exact (validate checks that the budget divides into collection steps): the training
        # iterations are spread over the intervals, the first ones one longer.
        train = max((self.steps - prefill * E) // E, 1)
        q, r = divmod(train, self.evals)
        rows = max(min(self.replay_size, self.steps) // E, prefill + 1)
        return Budget(prefill, tuple([q + 1] * r + [q] * (self.evals - r)), rows)

    @property
    def method(self) -> str:
        """A short label: 'sac', 'sac-ce-oracle', 'ddpg-retrace', ... (H shown separately)."""
        if self.expansion == "none":
            return self.agent
        short = {"critic": "ce", "actor": "ae", "retrace": "retrace"}[self.expansion]
        suffix = f"-{self.model}" if self.model != "none" else ""
        return f"{self.agent}-{short}{suffix}"

    def to_dict(self) -> dict[str, Any]:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - fields)
        if unknown:
            raise SpecError(
                f"unknown spec key {unknown[0]!r}; allowed: {', '.join(sorted(fields))}"
            )
        data = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**data)


def plain_at_h0(spec: RunSpec) -> RunSpec:
    """H = 0 is the plain agent: at H = 0 the model is never used, and CE's and Retrace's targets
    are the plain TD target, as is AE's objective with one particle. Such a spec becomes
    expansion 'none', model 'none' (particles kept: with P > 1 the plain target averages P
    next-action samples), so every H = 0 run of a method has the plain agent's run id. AE with
    P > 1 at H = 0 averages its objective over P actions and stays AE."""
    if spec.horizon == 0 and (
        spec.expansion in ("critic", "retrace")
        or (spec.expansion == "actor" and spec.particles == 1)
    ):
        return dataclasses.replace(spec, expansion="none", model="none")
    return spec


# Fields added after the first results were written: left out of the run id while at their
# default, so that adding a knob never changes the ids of runs already in a results directory.
ID_OMITTED_AT_DEFAULT = ("tv_horizons", "tv_particles", "tv_samples", "tv_mc_steps")
DEFAULT_SPEC = RunSpec()  # every field at its default (partial: env fields are None)


def run_id(spec: RunSpec, seed: int) -> str:
    """A stable 12-hex-digit id of (resolved spec, seed)."""
    fields = {
        k: v
        for k, v in spec.to_dict().items()
        if not (k in ID_OMITTED_AT_DEFAULT and getattr(spec, k) == getattr(DEFAULT_SPEC, k))
    }
    payload = json.dumps({"spec": fields, "seed": seed}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:12]


MAX_SEEDS = 1000  # seeds of one command (vmapped as one program)


def parse_seeds(text: str) -> list[int]:
    """'0,1,2' or '0-3' -> [0, 1, 2(, 3)]; raises SpecError on anything else (a reversed range,
    a repeated seed, more than `MAX_SEEDS` seeds)."""
    bad = f"bad seeds {text!r}; allowed: comma-separated non-negative integers or ranges like 0-3"
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-") if "-" in part[1:] else (part, "", "")
        try:
            lo_i, hi_i = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise SpecError(bad) from None
        if hi_i < lo_i:
            raise SpecError(
                f"bad seeds {text!r}: range {part!r} is reversed; allowed: LO-HI with LO <= HI"
            )
        if len(seeds) + hi_i - lo_i + 1 > MAX_SEEDS:
            raise SpecError(
                f"bad seeds {text!r}: more than {MAX_SEEDS} seeds; allowed: at most "
                f"{MAX_SEEDS} per command"
            )
        seeds.extend(range(lo_i, hi_i + 1))
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise SpecError(f"bad seeds {text!r}; allowed: distinct non-negative integers")
    return seeds

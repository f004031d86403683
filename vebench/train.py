"""`make_train(spec) -> Trainer`: one run as a few jitted programs, vmapped over seeds.

A run is: `init` (networks, replay, environments), `prefill` (uniform-random actions until the
replay holds `min_replay` transitions, then the learned model's pre-training), and `evals`
log intervals. Each interval is ONE jitted `lax.scan` over collection steps; every collection step
steps `num_envs` environments once, fits the learned model as its schedule says
(`vebench.model_schedule`: the paper's is one epoch over the replay) and makes `num_envs` agent
updates (one gradient update per real transition). Evaluation is its own program. Every program
takes and returns a `TrainState` with a leading seed axis, so `Trainer.train([0, 1, 2, 3])` runs
four seeds as one program.

Divergence, as in the paper (its runs stop): a seed whose losses or gradients become NaN/inf at
an update is marked diverged at that update's environment step (`diverged_step`), its
parameters stop changing, and its record ends there (`vebench.experiment`); the other seeds of
the program carry on.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from vebench import replay as rb
from vebench.agents import policies
from vebench.agents.actor_critic import ActorCritic, AgentConfig, AgentState
from vebench.agents.networks import Normalizer
from vebench.dynamics import LearnedDynamics, OracleDynamics
from vebench.ensemble import Ensemble
from vebench.envs import EnvState, Transition, make_env
from vebench.envs.core import step_and_reset
from vebench.model_schedule import MODEL_SCHEDULES
from vebench.spec import RunSpec
from vebench.target_analysis import target_statistics

PHASES = ("collect", "model_fit", "update")
PHASE_METRIC = {"collect": "collect", "model_fit": "model", "update": "update"}


@struct.dataclass
class TrainState:
    agent: AgentState
    obs_norm: Normalizer
    replay: rb.Replay
    env_state: EnvState  # [num_envs]
    model: Any  # EnsembleState for the learned model, else an empty dict
    key: jax.Array
    diverged_step: jax.Array  # int32 [] env_steps at the update that diverged, -1 if none
    env_steps: jax.Array  # int32 [] real agent steps so far (all envs)
    model_minibatches: jax.Array  # int32 [] learned-model minibatches so far (pre-training too)

    @property
    def diverged(self) -> jax.Array:
        """bool []: the seed has diverged (and its parameters are frozen)."""
        return self.diverged_step >= 0


@dataclasses.dataclass
class TrainResult:
    """Metrics per log interval: each array is [intervals, seeds]; times are seconds."""

    seeds: list[int]
    metrics: dict[str, np.ndarray]
    compile_s: float
    phase_s: dict[str, float]
    final_state: Any = None  # the TrainState after the last interval (leading seed axis)


class Trainer:
    """The compiled programs of one resolved `RunSpec`."""

    def __init__(self, spec: RunSpec):
        spec = spec.resolve()
        self.spec = spec
        self.env = make_env(
            spec.env,
            variant=spec.variant,
            backend=spec.backend,
            action_repeat=spec.action_repeat,
            episode_length=spec.episode_length,
        )
        env = self.env
        self.schedule = MODEL_SCHEDULES[spec.model_schedule]
        self.ensemble = None
        model = None
        if spec.model == "learned":
            self.ensemble = Ensemble(
                env.obs_size,
                env.action_size,
                members=spec.ensemble_size,
                hidden=spec.model_hidden,
                learning_rate=self.schedule.learning_rate,
            )
            model = LearnedDynamics(env, self.ensemble)
        elif spec.model == "oracle":
            model = OracleDynamics(env)
        config = AgentConfig(
            agent=spec.agent,
            expansion=spec.expansion,
            horizon=spec.horizon,
            particles=spec.particles,
            discount=spec.discount,
            tau=spec.tau,
            actor_lr=spec.actor_lr,
            critic_lr=spec.critic_lr,
            alpha_lr=spec.alpha_lr,
            init_alpha=spec.init_alpha,
            target_entropy=spec.target_entropy_scale * env.action_size,
            ddpg_noise=spec.ddpg_noise,
            retrace_lambda=spec.retrace_lambda,
            hidden=spec.hidden,
        )
        self.agent = ActorCritic(config, env.obs_size, env.action_size, model)
        self.tv_oracle = OracleDynamics(env) if spec.tv_horizons else None
        budget = spec.budget()
        self.prefill_iters, self.replay_rows = budget.prefill_iters, budget.replay_rows
        self.interval_iters = list(budget.interval_iters)
        self.window = spec.horizon + 1 if spec.expansion == "retrace" else 1
        self._programs: dict[str, Callable] = {}
        self._executables: dict[tuple[str, int], Callable] = {}

    # ----- single-seed pieces (vmapped and jitted in `_program`) ------------------------------
    def _init(self, key) -> TrainState:
        env, E = self.env, self.spec.num_envs
        agent_key, env_key, model_key, key = jax.random.split(key, 4)
        env_state = jax.vmap(env.reset)(jax.random.split(env_key, E))
        q, qd = jax.vmap(env.physics)(env_state)
        example = Transition(
            obs=env_state.obs,
            action=jnp.zeros((E, env.action_size)),
            reward=jnp.zeros(E),
            next_obs=env_state.obs,
            terminated=jnp.zeros(E, bool),
            truncated=jnp.zeros(E, bool),
            q=q,
            qd=qd,
            next_q=q,
            next_qd=qd,
            behaviour_logp=jnp.zeros(E),
        )
        model = self.ensemble.init(model_key) if self.ensemble else {}
        return TrainState(
            self.agent.init(agent_key),
            Normalizer.create(env.obs_size),
            rb.create(example, self.replay_rows),
            env_state,
            model,
            key,
            jnp.full((), -1, jnp.int32),
            jnp.zeros((), jnp.int32),
            jnp.zeros((), jnp.int32),
        )

    def _collect(self, state: TrainState, random_actions: bool) -> TrainState:
        env, E = self.env, self.spec.num_envs
        key, act_key, reset_key = jax.random.split(state.key, 3)
        obs = state.env_state.obs
        if random_actions:
            action = jax.random.uniform(act_key, (E, env.action_size), minval=-1.0, maxval=1.0)
            logp = jnp.full((E,), policies.uniform_log_prob(env.action_size))
        else:
            action, logp = self.agent.explore(state.agent, state.obs_norm, obs, act_key)
        step = lambda s, a, k, lp: step_and_reset(env, s, a, k, lp)  # noqa: E731
        env_state, transition = jax.vmap(step)(
            state.env_state, action, jax.random.split(reset_key, E), logp
        )
        return state.replace(
            env_state=env_state,
            replay=rb.add(state.replay, transition),
            obs_norm=state.obs_norm.update(transition.obs),
            key=key,
            env_steps=state.env_steps + E,
        )

    def _step_minibatches(self, state: TrainState) -> jax.Array:
        """The schedule's minibatches after a collection step, N the transitions in the replay
        (int32 [])."""
        n = state.replay.size * self.spec.num_envs
        count = self.schedule.step_minibatches(n, self.spec.model_batch_size, jnp.maximum)
        return count.astype(jnp.int32)

    def _fit_model(self, state: TrainState, minibatches) -> TrainState:
        """`minibatches` (an int or a traced int32 []) Adam steps of the ensemble, each on
        `model_batch_size` transitions per member drawn from the replay's training split."""
        if self.ensemble is None:
            return state
        spec = self.spec
        key, sub = jax.random.split(state.key)

        def one(i, model):
            b = rb.sample_split(
                state.replay,
                jax.random.fold_in(sub, i),
                (spec.ensemble_size, spec.model_batch_size),
                holdout=False,
            )
            return self.ensemble.update(model, b.obs, b.action, b.next_obs, b.reward)[0]

        model = jax.lax.fori_loop(0, minibatches, one, state.model)
        return state.replace(
            model=model, key=key, model_minibatches=state.model_minibatches + minibatches
        )

    def _update(self, state: TrainState):
        spec = self.spec
        key, sample_key, update_key = jax.random.split(state.key, 3)
        if self.window > 1:
            batch = rb.sample_windows(state.replay, sample_key, spec.batch_size, self.window)
        else:
            batch = rb.sample(state.replay, sample_key, spec.batch_size)
        agent, metrics = self.agent.update(
            state.agent, state.obs_norm, batch, state.model, update_key, frozen=state.diverged
        )
        applied = metrics.pop("applied")
        newly = ~applied & ~state.diverged  # `applied` is False for a frozen seed too
        return state.replace(
            agent=agent,
            key=key,
            diverged_step=jnp.where(newly, state.env_steps, state.diverged_step),
        ), metrics

    def _prefill(self, state: TrainState) -> TrainState:
        state = jax.lax.scan(
            lambda s, _: (self._collect(s, True), None), state, None, length=self.prefill_iters
        )[0]
        return self._fit_model(
            state,
            self.schedule.pretrain_minibatches(
                self.prefill_iters * self.spec.num_envs, self.spec.model_batch_size
            ),
        )

    def _interval(self, state: TrainState, iterations):
        """`iterations` (an int32 [], traced: one program serves intervals of any length)
        collection iterations, then the interval's diagnostics; metrics are means over the
        iterations."""
        E = self.spec.num_envs

        def iteration(state):
            state = self._collect(state, False)
            state = self._fit_model(state, self._step_minibatches(state))
            state, metrics = jax.lax.scan(lambda s, _: self._update(s), state, None, length=E)
            return state, jax.tree.map(jnp.mean, metrics)

        zeros = jax.tree.map(
            lambda x: jnp.zeros(x.shape, x.dtype), jax.eval_shape(iteration, state)[1]
        )

        def body(_, carry):
            state, sums = carry
            state, metrics = iteration(state)
            return state, jax.tree.map(jnp.add, sums, metrics)

        state, sums = jax.lax.fori_loop(0, iterations, body, (state, zeros))
        metrics = {k: v / iterations for k, v in sums.items()}
        metrics["model_error"] = self._model_error(state)
        metrics["model_error_h"] = self._model_rollout_error(state)
        metrics["diverged"] = state.diverged.astype(jnp.float32)
        metrics["diverged_step"] = state.diverged_step.astype(jnp.float32)
        metrics["model_minibatches"] = state.model_minibatches.astype(jnp.float32)
        metrics["env_steps"] = state.env_steps.astype(jnp.float32)
        return state, metrics

    def _model_error(self, state: TrainState) -> jax.Array:
        """Held-out one-step MSE of the learned model's mean next observation (NaN without one)."""
        if self.ensemble is None:
            return jnp.full((), jnp.nan)
        b = rb.sample_split(state.replay, jax.random.fold_in(state.key, 7), (1024,), holdout=True)
        return self.ensemble.one_step_error(state.model, b.obs, b.action, b.next_obs)

    def _model_rollout_error(self, state: TrainState, samples: int = 256) -> jax.Array:
        """H-step open-loop error of the learned model against the oracle (NaN without one).

        From held-out replay states, the oracle and the learned model are rolled H steps with the
        same actions (the current policy's, sampled along the oracle's trajectory); the result is
        the mean squared difference of the observations after H steps, over states whose oracle
        rollout did not terminate. H is the run's horizon.
        """
        H = self.spec.horizon
        if self.ensemble is None or H == 0 or self.env.backend not in ("generalized", "analytic"):
            return jnp.full((), jnp.nan)
        key = jax.random.fold_in(state.key, 13)
        b = rb.sample_split(state.replay, key, (samples,), holdout=True)
        oracle, learned = OracleDynamics(self.env), self.agent.model
        act = self.agent.act_fn(state.agent.policy, state.obs_norm)

        def step(carry, key):
            o_carry, o_obs, l_obs, alive = carry
            act_key, model_key = jax.random.split(key)
            action, _ = act(o_obs, act_key)
            o_carry, o_obs, _, terminated = oracle.step(None, o_carry, action, model_key)
            _, l_obs, _, _ = learned.step(state.model, l_obs, action, model_key)
            return (o_carry, o_obs, l_obs, alive & ~terminated), None

        start = (oracle.start(None, b.obs, b.q, b.qd), b.obs, b.obs, jnp.ones(samples, bool))
        (_, o_obs, l_obs, alive), _ = jax.lax.scan(step, start, jax.random.split(key, H))
        sq = jnp.mean((o_obs - l_obs) ** 2, axis=-1)
        return jnp.sum(jnp.where(alive, sq, 0.0)) / jnp.maximum(alive.sum(), 1)

    def _evaluate(self, state: TrainState) -> jax.Array:
        """Mean undiscounted return of `eval_episodes` parallel episodes of the current policy."""
        env, n = self.env, self.spec.eval_episodes
        reset_key, act_key = jax.random.split(jax.random.fold_in(state.key, 11))
        env_state = jax.vmap(env.reset)(jax.random.split(reset_key, n))

        def step(carry, key):
            env_state, total, alive = carry
            action = self.agent.evaluate_action(state.agent, state.obs_norm, env_state.obs, key)
            nxt, reward, terminated = jax.vmap(env.step)(env_state, action)
            return (nxt, total + jnp.where(alive, reward, 0.0), alive & ~terminated), None

        carry = (env_state, jnp.zeros(n), jnp.ones(n, bool))
        (_, total, _), _ = jax.lax.scan(
            step, carry, jax.random.split(act_key, env.max_episode_steps)
        )
        return total.mean()

    def _target_variance(self, state: TrainState) -> dict[str, jax.Array]:
        """`target_analysis.target_statistics` on `tv_samples` replay samples with the current
        policy and target critic (the ones the critic's targets use), keys prefixed 'tv_'."""
        spec, agent = self.spec, self.agent
        sample_key, key = jax.random.split(jax.random.fold_in(state.key, 17))
        batch = rb.sample(state.replay, sample_key, spec.tv_samples)
        out = target_statistics(
            self.tv_oracle,
            agent.act_fn(agent.target_policy_params(state.agent), state.obs_norm),
            agent.q_fn(state.agent.target_critic, state.obs_norm),
            batch,
            agent.alpha(state.agent),
            spec.discount,
            spec.tv_horizons,
            spec.tv_particles,
            spec.tv_mc_steps,
            key,
        )
        return {f"tv_{k}": v for k, v in out.items()}

    # ----- compiled programs ------------------------------------------------------------------
    def _program(self, name: str) -> Callable:
        if name not in self._programs:
            E = self.spec.num_envs
            fn = {
                "init": self._init,
                "prefill": self._prefill,
                "interval": self._interval,
                "evaluate": self._evaluate,
                "target_variance": self._target_variance,
                # One collection iteration's phases on their own, for the phase split.
                "collect": lambda s: self._collect(s, False),
                "model_fit": lambda s: self._fit_model(s, self._step_minibatches(s)),
                "update": lambda s: jax.lax.scan(lambda s, _: self._update(s), s, None, length=E)[
                    0
                ],
            }[name]
            # The interval's iteration count is shared by the seeds (not vmapped).
            in_axes = (0, None) if name == "interval" else 0
            self._programs[name] = jax.jit(jax.vmap(fn, in_axes=in_axes))
        return self._programs[name]

    def train(
        self, seeds: list[int], on_interval: Callable[[int, dict], None] | None = None
    ) -> TrainResult:
        """Run every seed of `seeds` as one vmapped program; returns per-interval metrics.

        Compile time is measured apart (ahead-of-time lowering and compiling of each program);
        `phase_s` holds the wall time spent in prefill, training intervals and evaluation.
        Collection, model fitting and updates interleave inside one interval program, so their
        split (`time_collect_s`, `time_model_s`, `time_update_s` per interval) is estimated: each
        phase's program is timed on its own once (with `spec.profile_phases`), and the measured
        interval time is divided in those proportions.
        """
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds, jnp.uint32))
        compile_s = 0.0

        def compiled(name, *args):
            # Compiled once per (program, number of seeds) and kept: a second `train` call with
            # as many seeds reuses the executables.
            nonlocal compile_s
            if (name, len(seeds)) not in self._executables:
                t0 = time.perf_counter()
                exe = self._program(name).lower(*args).compile()
                compile_s += time.perf_counter() - t0
                self._executables[(name, len(seeds))] = exe
            return self._executables[(name, len(seeds))]

        phase_s = {"prefill": 0.0, "train": 0.0, "evaluate": 0.0}
        state = compiled("init", keys)(keys)
        prefill = compiled("prefill", state)
        t0 = time.perf_counter()
        state = jax.block_until_ready(prefill(state))
        phase_s["prefill"] += time.perf_counter() - t0
        interval = compiled("interval", state, jnp.int32(self.interval_iters[0]))
        evaluate = compiled("evaluate", state)
        analyse = compiled("target_variance", state) if self.tv_oracle is not None else None
        shares = None
        if self.spec.profile_phases:
            costs = {}
            for phase in PHASES:
                exe = compiled(phase, state)
                jax.block_until_ready(exe(state))
                t0 = time.perf_counter()
                jax.block_until_ready(exe(state))
                costs[phase] = time.perf_counter() - t0
            shares = {p: c / sum(costs.values()) for p, c in costs.items()}
        rows: list[dict[str, np.ndarray]] = []
        for i in range(self.spec.evals):
            t0 = time.perf_counter()
            state, metrics = jax.block_until_ready(
                interval(state, jnp.int32(self.interval_iters[i]))
            )
            t1 = time.perf_counter()
            eval_return = jax.block_until_ready(evaluate(state))
            t2 = time.perf_counter()
            phase_s["train"] += t1 - t0
            phase_s["evaluate"] += t2 - t1
            row = {k: np.asarray(v) for k, v in metrics.items()}
            row["eval_return"] = np.asarray(eval_return)
            row["time_train_s"] = np.full(len(seeds), t1 - t0)
            row["time_eval_s"] = np.full(len(seeds), t2 - t1)
            if analyse is not None:
                tv = jax.block_until_ready(analyse(state))
                row.update({k: np.asarray(v) for k, v in tv.items()})
                row["time_tv_s"] = np.full(len(seeds), time.perf_counter() - t2)
                phase_s["target_variance"] = phase_s.get("target_variance", 0.0) + float(
                    row["time_tv_s"][0]
                )
            for phase, share in (shares or {}).items():
                row[f"time_{PHASE_METRIC[phase]}_s"] = np.full(len(seeds), share * (t1 - t0))
                phase_s[phase] = phase_s.get(phase, 0.0) + share * (t1 - t0)
            rows.append(row)
            if on_interval is not None:
                on_interval(i, row)
        stacked = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
        return TrainResult(list(seeds), stacked, compile_s, phase_s, state)


def make_train(spec: RunSpec) -> Trainer:
    """The trainer of `spec` (resolved and validated); call `.train(seeds)`."""
    return Trainer(spec)

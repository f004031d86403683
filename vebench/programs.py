"""The programs of one run: pure single-seed functions of a resolved `RunSpec`.

`RunPrograms(spec)` builds the run's parts (environment, agent, learned ensemble, model schedule,
budget) and defines, for ONE seed, the programs a run is made of:

- `init(key) -> TrainState`: networks, an empty replay, `num_envs` reset environments;
- `prefill(state)`: uniform-random actions until the replay holds `min_replay` transitions, then
  the learned model's pre-training;
- `interval(state, iterations)`: `iterations` collection steps as one `lax.fori_loop` (every step
  collects `num_envs` transitions, fits the learned model as its schedule says and makes
  `num_envs` agent updates), then the interval's diagnostics (`vebench.diagnostics`);
- `evaluate(state)`: the mean return of `eval_episodes` parallel episodes.

and their parts (`collect`, `fit_model`, `update`). Every program takes and returns a
`TrainState` without a seed axis; the driver (`vebench.train.Trainer`) vmaps them over seeds,
compiles and runs them. The benchmark (`bench/throughput.py`) times the same functions.

Divergence, as in the paper (its runs stop): a seed whose losses or gradients become NaN/inf at
an update is marked diverged at that update's environment step (`diverged_step`), and its
parameters stop changing.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from vebench import diagnostics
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


@struct.dataclass
class TrainState:
    """Everything one seed's run carries between programs (no seed axis here; the driver adds a
    leading one)."""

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


class RunPrograms:
    """The single-seed programs of one resolved `RunSpec` (pure functions of the spec; the
    driver `vebench.train.Trainer` vmaps, jits and runs them)."""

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
        # At H = 0 the agent never rolls its model (AE with P > 1 stays AE there, see
        # `spec.plain_at_h0`), so a learned model is not fitted: `fit_model` only advances the
        # key as a fit would, and the agent's numbers are those of a run that fits it.
        self.fits_model = self.ensemble is not None and spec.horizon > 0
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

    def init(self, key) -> TrainState:
        """A fresh run from one PRNG key (uint32 [2]): networks, normaliser, empty replay of
        `replay_rows` rows of `num_envs` transitions, reset environments [num_envs]."""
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

    def collect(self, state: TrainState, random_actions: bool) -> TrainState:
        """One collection step: `num_envs` environments step once (with the exploration policy,
        or uniform actions when `random_actions`); the transitions go to the replay."""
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

    def step_minibatches(self, state: TrainState) -> jax.Array:
        """The schedule's minibatches after a collection step, N the transitions in the replay
        (int32 [])."""
        n = state.replay.size * self.spec.num_envs
        count = self.schedule.step_minibatches(n, self.spec.model_batch_size, jnp.maximum)
        return count.astype(jnp.int32)

    def fit_model(self, state: TrainState, minibatches) -> TrainState:
        """`minibatches` (an int or a traced int32 []) Adam steps of the ensemble, each on
        `model_batch_size` transitions per member drawn from the replay's training split."""
        if self.ensemble is None:
            return state
        spec = self.spec
        key, sub = jax.random.split(state.key)
        if not self.fits_model:
            return state.replace(key=key)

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

    def update(self, state: TrainState):
        """One agent update on a replay minibatch (windows of H+1 steps for Retrace); returns
        (state, metrics of the update: scalars)."""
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

    def prefill(self, state: TrainState) -> TrainState:
        """`prefill_iters` collection steps with uniform actions, then the schedule's model
        pre-training (nothing without a learned model)."""
        state = jax.lax.scan(
            lambda s, _: (self.collect(s, True), None), state, None, length=self.prefill_iters
        )[0]
        return self.fit_model(
            state,
            self.schedule.pretrain_minibatches(
                self.prefill_iters * self.spec.num_envs, self.spec.model_batch_size
            ),
        )

    def interval(self, state: TrainState, iterations):
        """`iterations` (an int32 [], traced: one program serves intervals of any length)
        collection iterations, then the interval's diagnostics; metrics are means over the
        iterations."""
        E = self.spec.num_envs

        def iteration(state):
            state = self.collect(state, False)
            state = self.fit_model(state, self.step_minibatches(state))
            state, metrics = jax.lax.scan(lambda s, _: self.update(s), state, None, length=E)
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
        metrics["model_error"] = diagnostics.model_error(self, state)
        metrics["model_error_h"] = diagnostics.model_rollout_error(self, state)
        metrics["diverged"] = state.diverged.astype(jnp.float32)
        metrics["diverged_step"] = state.diverged_step.astype(jnp.float32)
        metrics["model_minibatches"] = state.model_minibatches.astype(jnp.float32)
        metrics["env_steps"] = state.env_steps.astype(jnp.float32)
        return state, metrics

    def evaluate(self, state: TrainState) -> jax.Array:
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

"""The SAC / DDPG update with H = 0 targets, Retrace, critic expansion or actor expansion.

SAC: tanh-Gaussian policy, learned temperature alpha, targets from the current policy and the
Polyak-averaged double-Q. DDPG: the same networks with a deterministic tanh policy, alpha = 0,
Gaussian exploration noise, and Polyak-averaged target networks for both actor and critic.
One `update` call is one gradient step of critic, actor (and alpha) on one minibatch.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from vebench import expansion as ve
from vebench.agents import policies
from vebench.agents.networks import DoubleQ, Normalizer, PolicyNet


@struct.dataclass
class AgentState:
    policy: dict
    critic: dict
    target_policy: dict  # DDPG's Polyak-averaged target actor; SAC keeps its initial copy unused
    target_critic: dict
    policy_opt: optax.OptState
    critic_opt: optax.OptState
    log_alpha: jax.Array
    alpha_opt: optax.OptState


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    agent: str  # 'sac' | 'ddpg'
    expansion: str  # 'none' | 'critic' | 'actor' | 'retrace'
    horizon: int
    particles: int
    discount: float
    tau: float
    actor_lr: float
    critic_lr: float
    alpha_lr: float
    init_alpha: float
    target_entropy: float
    ddpg_noise: float
    retrace_lambda: float
    hidden: tuple[int, ...]


def _grad_stats(grads) -> tuple[jax.Array, jax.Array]:
    """Mean and standard deviation over all entries of a gradient tree (no concatenated copy)."""
    leaves = jax.tree.leaves(grads)
    n = sum(g.size for g in leaves)
    mean = sum(g.sum() for g in leaves) / n
    var = sum(((g - mean) ** 2).sum() for g in leaves) / n
    return mean, jnp.sqrt(var)


def critic_regression_loss(q: jax.Array, target: jax.Array) -> jax.Array:
    """0.5 * the mean over both heads and the batch of (q - target)^2, as the authors' critic
    loss (`model_based_rl/critic_losses.py`). q [2, B] (the double-Q heads), target [B]."""
    return 0.5 * jnp.mean((q - target[None]) ** 2)


def _gate(ok, new, old):
    """`new` where `ok`, else `old` (a tree select that XLA fuses into the optimiser's loops)."""
    return jax.tree.map(lambda n, o: jnp.where(ok, n, o), new, old)


class ActorCritic:
    """Networks, optimisers and the update of one agent; `model` is a dynamics model or None."""

    def __init__(self, config: AgentConfig, obs_size: int, action_size: int, model=None):
        self.cfg = config
        self.obs_size, self.action_size = obs_size, action_size
        self.model = model
        self.policy_net = PolicyNet(action_size, config.hidden)
        self.critic_net = DoubleQ(config.hidden)
        self.policy_optim = optax.adam(config.actor_lr)
        self.critic_optim = optax.adam(config.critic_lr)
        self.alpha_optim = optax.adam(config.alpha_lr)

    @property
    def is_sac(self) -> bool:
        return self.cfg.agent == "sac"

    def init(self, key: jax.Array) -> AgentState:
        pk, ck = jax.random.split(key)
        obs, act = jnp.zeros((1, self.obs_size)), jnp.zeros((1, self.action_size))
        policy = self.policy_net.init(pk, obs)["params"]
        critic = self.critic_net.init(ck, obs, act)["params"]
        log_alpha = jnp.log(jnp.asarray(self.cfg.init_alpha if self.is_sac else 1.0))
        return AgentState(
            policy,
            critic,
            policy,
            critic,
            self.policy_optim.init(policy),
            self.critic_optim.init(critic),
            log_alpha,
            self.alpha_optim.init(log_alpha),
        )

    # ----- policies -------------------------------------------------------------------------
    def _head(self, params, norm: Normalizer, obs):
        return self.policy_net.apply({"params": params}, norm(obs))

    def act_fn(self, params, norm: Normalizer):
        """The target/expansion policy as act(obs, key) -> (action, log pi); DDPG: logp = 0."""

        def act(obs, key):
            mean, log_std = self._head(params, norm, obs)
            if self.is_sac:
                return policies.tanh_gaussian_sample(mean, log_std, key)
            return policies.deterministic_action(mean), jnp.zeros(obs.shape[:-1])

        return act

    def explore(self, state: AgentState, norm: Normalizer, obs, key):
        """Behaviour action and its log-density, obs [E, O] -> ([E, A], [E])."""
        mean, log_std = self._head(state.policy, norm, obs)
        if self.is_sac:
            return policies.tanh_gaussian_sample(mean, log_std, key)
        return policies.noisy_action(mean, self.cfg.ddpg_noise, key)

    def evaluate_action(self, state: AgentState, norm: Normalizer, obs, key):
        """Evaluation action: SAC samples from its policy, DDPG takes the mean."""
        mean, log_std = self._head(state.policy, norm, obs)
        if self.is_sac:
            return policies.tanh_gaussian_sample(mean, log_std, key)[0]
        return policies.deterministic_action(mean)

    def _log_pi(self, params, norm, obs, action):
        """log pi(action|obs) of the target policy (DDPG: smoothed by its exploration noise)."""
        mean, log_std = self._head(params, norm, obs)
        if self.is_sac:
            return policies.tanh_gaussian_log_prob(mean, log_std, action)
        return policies.smoothed_log_prob(mean, self.cfg.ddpg_noise, action)

    def q_fn(self, critic_params, norm: Normalizer):
        return lambda obs, action: self.critic_net.apply(
            {"params": critic_params}, norm(obs), action
        ).min(0)

    # ----- targets --------------------------------------------------------------------------
    def alpha(self, state: AgentState) -> jax.Array:
        """The entropy temperature (DDPG: 0, no entropy terms)."""
        return jnp.exp(state.log_alpha) if self.is_sac else jnp.zeros(())

    def target_policy_params(self, state: AgentState):
        """The policy that critic targets roll out: SAC's current one, DDPG's target network."""
        return state.policy if self.is_sac else state.target_policy

    def critic_target(self, state: AgentState, norm, batch, model_params, alpha, key):
        """Regression target for Q(s, a) [B]; batch is Transition [B] or windows [B, H+1]."""
        cfg = self.cfg
        target_policy = self.target_policy_params(state)
        act = self.act_fn(target_policy, norm)
        q_target = self.q_fn(state.target_critic, norm)
        if cfg.expansion == "retrace" and cfg.horizon > 0:
            log_pi = lambda obs, action: self._log_pi(target_policy, norm, obs, action)  # noqa
            return jax.vmap(
                lambda k: ve.retrace_target(
                    batch, act, q_target, log_pi, alpha, cfg.discount, cfg.retrace_lambda, k
                )
            )(jax.random.split(key, cfg.particles)).mean(0)
        if cfg.expansion == "critic" and cfg.horizon > 0:
            return ve.critic_expansion_target(
                self.model,
                model_params,
                act,
                q_target,
                batch,
                alpha,
                cfg.discount,
                cfg.horizon,
                cfg.particles,
                key,
            )

        def one(key):
            next_action, next_logp = act(batch.next_obs, key)
            v = q_target(batch.next_obs, next_action) - alpha * next_logp
            return batch.reward + cfg.discount * (1.0 - batch.terminated) * v

        return jax.vmap(one)(jax.random.split(key, cfg.particles)).mean(0)

    # ----- update ---------------------------------------------------------------------------
    def update(self, state: AgentState, norm: Normalizer, batch, model_params, key, frozen=False):
        """One gradient step on a minibatch. Returns (new state, metrics dict of scalars).

        The step is applied only if every loss and gradient statistic is finite and `frozen`
        (a bool scalar, e.g. "already diverged") is False; `metrics["applied"]` says whether it
        was. Finite gradients give finite Adam updates, so this keeps the parameters finite
        without a pass over them.
        """
        cfg = self.cfg
        target_key, actor_key = jax.random.split(key)
        alpha = self.alpha(state)
        first = batch if cfg.expansion != "retrace" else jax.tree.map(lambda x: x[:, 0], batch)

        target = jax.lax.stop_gradient(
            self.critic_target(state, norm, batch, model_params, alpha, target_key)
        )

        def critic_loss(params):
            q = self.critic_net.apply({"params": params}, norm(first.obs), first.action)
            return critic_regression_loss(q, target)

        def actor_loss(params):
            act = self.act_fn(params, norm)
            q_fn = self.q_fn(jax.lax.stop_gradient(state.critic), norm)
            if cfg.expansion == "actor":
                loss, logp = ve.actor_expansion_objective(
                    self.model,
                    model_params,
                    act,
                    q_fn,
                    first,
                    alpha,
                    cfg.discount,
                    cfg.horizon,
                    cfg.particles,
                    actor_key,
                )
            else:
                action, logp = act(first.obs, actor_key)
                loss = (alpha * logp - q_fn(first.obs, action)).mean()
            return loss, logp

        c_loss, c_grads = jax.value_and_grad(critic_loss)(state.critic)
        (a_loss, logp), a_grads = jax.value_and_grad(actor_loss, has_aux=True)(state.policy)
        c_mean, c_std = _grad_stats(c_grads)
        a_mean, a_std = _grad_stats(a_grads)
        entropy = -jax.lax.stop_gradient(logp).mean()
        checks = jnp.stack([c_loss, a_loss, c_mean, c_std, a_mean, a_std, entropy])
        ok = jnp.all(jnp.isfinite(checks)) & ~jnp.asarray(frozen)
        c_updates, critic_opt = self.critic_optim.update(c_grads, state.critic_opt, state.critic)
        a_updates, policy_opt = self.policy_optim.update(a_grads, state.policy_opt, state.policy)
        critic = optax.apply_updates(state.critic, c_updates)
        policy = optax.apply_updates(state.policy, a_updates)
        polyak = lambda t, o: (1.0 - cfg.tau) * t + cfg.tau * o  # noqa: E731
        target_critic = jax.tree.map(polyak, state.target_critic, critic)
        target_policy = (
            jax.tree.map(polyak, state.target_policy, policy)
            if not self.is_sac
            else state.target_policy
        )
        log_alpha, alpha_opt = state.log_alpha, state.alpha_opt
        if self.is_sac:
            # The authors' temperature loss, alpha * (entropy - target) with alpha = exp(log
            # alpha): its gradient in log alpha carries the factor alpha.
            alpha_grad = jax.grad(lambda la: jnp.exp(la) * (entropy - cfg.target_entropy))(
                state.log_alpha
            )
            alpha_update, alpha_opt = self.alpha_optim.update(alpha_grad, state.alpha_opt)
            log_alpha = optax.apply_updates(state.log_alpha, alpha_update)
        new = _gate(
            ok,
            AgentState(
                policy,
                critic,
                target_policy,
                target_critic,
                policy_opt,
                critic_opt,
                log_alpha,
                alpha_opt,
            ),
            state,
        )
        metrics = {
            "applied": ok,
            "critic_loss": c_loss,
            "actor_loss": a_loss,
            "alpha": alpha,
            "entropy": entropy if self.is_sac else jnp.zeros(()),
            "critic_grad_mean": c_mean,
            "critic_grad_std": c_std,
            "actor_grad_mean": a_mean,
            "actor_grad_std": a_std,
        }
        return new, metrics

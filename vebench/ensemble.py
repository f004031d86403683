"""The learned dynamics model: a probabilistic ensemble (PETS / MBPO style).

Each of `members` MLPs maps the normalised (obs, action) to the mean and log-variance of
(obs change, reward). Log-variances are bounded softly by learned maxima and minima (PETS), the
loss is the Gaussian negative log-likelihood plus a small penalty that keeps the bounds tight, and
a prediction uses one member drawn uniformly per sample.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from vebench.agents.networks import MLP, Normalizer

LOGVAR_BOUND_PENALTY = 0.01


class EnsembleNet(nn.Module):
    """inputs [M, N, O+A] -> (mean [M, N, O+1], logvar [M, N, O+1]): member m sees inputs[m]."""

    members: int
    out_size: int
    hidden: Sequence[int] = (256, 256, 256, 256)

    @nn.compact
    def __call__(self, x: jax.Array):
        heads = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=0,
            out_axes=0,
            axis_size=self.members,
        )
        out = heads(self.hidden, 2 * self.out_size)(x)
        mean, raw_logvar = jnp.split(out, 2, axis=-1)
        max_logvar = self.param("max_logvar", nn.initializers.constant(0.5), (self.out_size,))
        min_logvar = self.param("min_logvar", nn.initializers.constant(-10.0), (self.out_size,))
        logvar = max_logvar - nn.softplus(max_logvar - raw_logvar)
        logvar = min_logvar + nn.softplus(logvar - min_logvar)
        return mean, logvar


@struct.dataclass
class EnsembleState:
    """Parameters, optimiser state and input normaliser of the ensemble."""

    params: dict
    opt_state: optax.OptState
    inputs: Normalizer


class Ensemble:
    """Builds, trains and samples the ensemble for an environment of the given sizes."""

    def __init__(
        self,
        obs_size: int,
        action_size: int,
        *,
        members: int = 5,
        hidden: Sequence[int] = (256, 256, 256, 256),
        learning_rate: float = 1e-3,
    ):
        self.obs_size, self.action_size, self.members = obs_size, action_size, members
        self.net = EnsembleNet(members, obs_size + 1, tuple(hidden))
        self.optimizer = optax.adam(learning_rate)

    def init(self, key: jax.Array) -> EnsembleState:
        dummy = jnp.zeros((self.members, 1, self.obs_size + self.action_size))
        params = self.net.init(key, dummy)["params"]
        return EnsembleState(
            params, self.optimizer.init(params), Normalizer.create(self.obs_size + self.action_size)
        )

    def _apply(self, state: EnsembleState, obs, action):
        x = state.inputs(jnp.concatenate([obs, action], axis=-1))
        return self.net.apply({"params": state.params}, x)

    def loss(self, params, state: EnsembleState, obs, action, next_obs, reward):
        """Gaussian NLL summed over the output dimensions and averaged over members and samples
        (the authors' reduction), plus the log-variance bound penalty. Inputs [M, N, ...]
        (member-major)."""
        mean, logvar = self._apply(state.replace(params=params), obs, action)
        target = jnp.concatenate([next_obs - obs, reward[..., None]], axis=-1)
        nll = ((mean - target) ** 2 * jnp.exp(-logvar) + logvar).sum(-1).mean()
        bounds = params["max_logvar"].sum() - params["min_logvar"].sum()
        return nll + LOGVAR_BOUND_PENALTY * bounds

    def update(self, state: EnsembleState, obs, action, next_obs, reward):
        """One Adam step on member-major batches [M, N, ...]; updates the input normaliser first."""
        flat = jnp.concatenate([obs, action], axis=-1).reshape(-1, self.obs_size + self.action_size)
        state = state.replace(inputs=state.inputs.update(flat))
        loss, grads = jax.value_and_grad(self.loss)(
            state.params, state, obs, action, next_obs, reward
        )
        updates, opt_state = self.optimizer.update(grads, state.opt_state, state.params)
        return state.replace(
            params=optax.apply_updates(state.params, updates), opt_state=opt_state
        ), loss

    def one_step_error(self, state: EnsembleState, obs, action, next_obs):
        """Mean squared error of every member's mean next observation; inputs [N, ...]."""
        tile = lambda x: jnp.broadcast_to(x, (self.members,) + x.shape)  # noqa: E731
        mean, _ = self._apply(state, tile(obs), tile(action))
        return jnp.mean((obs + mean[..., :-1] - next_obs) ** 2)

    def sample(self, state: EnsembleState, obs, action, key):
        """Sample (next_obs [..., O], reward [...]) with one member drawn uniformly per sample.

        The batch is shuffled and split into `members` equal chunks, one per member, so each
        prediction costs one MLP pass (not `members`); with the random shuffle every sample's
        member is uniform. Reparameterised, so differentiable in obs and action.
        """
        batch_shape = obs.shape[:-1]
        obs_f = obs.reshape(-1, self.obs_size)
        act_f = action.reshape(-1, self.action_size)
        n = obs_f.shape[0]
        chunk = -(-n // self.members)
        pad = chunk * self.members - n
        perm_key, noise_key = jax.random.split(key)
        perm = jax.random.permutation(perm_key, chunk * self.members)
        padded = lambda x: jnp.concatenate([x, jnp.zeros((pad,) + x.shape[1:], x.dtype)])  # noqa
        by_member = lambda x: padded(x)[perm].reshape((self.members, chunk) + x.shape[1:])  # noqa
        mean, logvar = self._apply(state, by_member(obs_f), by_member(act_f))
        out = mean + jnp.exp(0.5 * logvar) * jax.random.normal(noise_key, mean.shape)
        out = out.reshape(chunk * self.members, -1)
        out = jnp.zeros_like(out).at[perm].set(out)[:n]
        next_obs = obs_f + out[:, :-1]
        return next_obs.reshape(obs.shape), out[:, -1].reshape(batch_shape)

"""Networks (flax.linen) and the running observation normaliser.

Shapes: obs [..., obs_size], action [..., action_size]. The double-Q critic is two MLPs vmapped
over a leading member axis, so both heads run as one batched matrix product.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct


class MLP(nn.Module):
    """ReLU MLP: hidden layers of the given sizes, then a linear output of size `out`. Weights
    fan-in truncated normal (flax's lecun_normal: the authors' VarianceScaling(1, fan_in,
    truncated_normal)); biases start at `bias` (the authors: 0.1 in actor and critic, 0 in the
    model)."""

    hidden: Sequence[int]
    out: int
    bias: float = 0.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        init = nn.initializers.constant(self.bias)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width, bias_init=init)(x))
        return nn.Dense(self.out, bias_init=init)(x)


AGENT_BIAS_INIT = 0.1  # actor and critic biases at initialisation (the authors' value)


# Bounds of the pre-tanh log standard deviation. The lower bound also bounds log pi of saturated
# actions, whose tanh Jacobian term otherwise makes entropy targets explode.
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class PolicyNet(nn.Module):
    """obs [..., O] -> (mean [..., A], log_std [..., A]) of the pre-tanh Gaussian."""

    action_size: int
    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array):
        out = MLP(self.hidden, 2 * self.action_size, AGENT_BIAS_INIT)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class DoubleQ(nn.Module):
    """(obs [..., O], action [..., A]) -> Q [2, ...]: two independent Q heads."""

    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        heads = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=2,
        )
        return heads(self.hidden, 1, AGENT_BIAS_INIT)(jnp.concatenate([obs, action], axis=-1))[
            ..., 0
        ]


@struct.dataclass
class Normalizer:
    """Running mean and variance of observations (parallel Welford update).

    count [], mean [O], m2 [O] (sum of squared deviations).
    """

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @classmethod
    def create(cls, size: int) -> Normalizer:
        return cls(jnp.zeros(()), jnp.zeros((size,)), jnp.zeros((size,)))

    def update(self, batch: jax.Array) -> Normalizer:
        """Fold in a batch [N, O]."""
        n = batch.shape[0]
        b_mean = batch.mean(0)
        b_m2 = ((batch - b_mean) ** 2).sum(0)
        total = self.count + n
        delta = b_mean - self.mean
        mean = self.mean + delta * n / total
        m2 = self.m2 + b_m2 + delta**2 * self.count * n / total
        return Normalizer(total, mean, m2)

    @property
    def std(self) -> jax.Array:
        return jnp.sqrt(self.m2 / jnp.maximum(self.count, 1.0) + 1e-6)

    def __call__(self, obs: jax.Array) -> jax.Array:
        """Normalised obs, clipped to +-10 standard deviations (stats not differentiated)."""
        mean, std = jax.lax.stop_gradient((self.mean, self.std))
        return jnp.clip((obs - mean) / std, -10.0, 10.0)

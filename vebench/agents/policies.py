"""Action distributions of SAC (tanh-Gaussian) and DDPG (deterministic tanh, explored with
Gaussian noise added before the tanh, as the authors' `model_based_rl/policies.py`).

All functions take the policy head's (mean [..., A], log_std [..., A]) and return per-sample
scalars summed over the action dimension. Actions live in [-1, 1].
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_LOG_2PI = math.log(2.0 * math.pi)
_ATANH_CLIP = 1.0 - 1e-6


def _gaussian_logpdf(x, mean, log_std):
    return -0.5 * (((x - mean) / jnp.exp(log_std)) ** 2 + _LOG_2PI) - log_std


def _log_tanh_jacobian(u):
    # log(1 - tanh(u)^2), written to be stable for large |u|.
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def tanh_gaussian_sample(mean, log_std, key):
    """Reparameterised sample a = tanh(mean + std * eps) and its log-density log pi(a)."""
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    logp = (_gaussian_logpdf(u, mean, log_std) - _log_tanh_jacobian(u)).sum(-1)
    return jnp.tanh(u), logp


def tanh_gaussian_log_prob(mean, log_std, action):
    """log pi(action) under the tanh-Gaussian, for a given action in [-1, 1]."""
    u = jnp.arctanh(jnp.clip(action, -_ATANH_CLIP, _ATANH_CLIP))
    return (_gaussian_logpdf(u, mean, log_std) - _log_tanh_jacobian(u)).sum(-1)


def deterministic_action(mean):
    """DDPG's action: tanh of the policy head's mean."""
    return jnp.tanh(mean)


def noisy_action(mean, noise_std: float, key):
    """DDPG exploration: tanh(mean + N(0, noise_std^2)) (noise before the tanh, so actions stay
    in [-1, 1] without clipping), and its log-density (a tanh-Gaussian's)."""
    return tanh_gaussian_sample(mean, jnp.full_like(mean, math.log(noise_std)), key)


def smoothed_log_prob(mean, noise_std: float, action):
    """log-density of `action` under tanh(mean + N(0, noise_std^2)): DDPG's target policy for
    Retrace.

    A deterministic policy has no density, so Retrace's ratio pi/mu uses the policy smoothed by
    the same noise it explores with.
    """
    return tanh_gaussian_log_prob(mean, jnp.full_like(mean, math.log(noise_std)), action)


def uniform_log_prob(action_size: int) -> float:
    """log-density of the uniform distribution on [-1, 1]^A (the prefill policy)."""
    return -action_size * math.log(2.0)

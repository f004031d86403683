"""A jittable ring buffer of transitions from parallel environments, with window sampling.

Storage is time-major per environment: every leaf of `data` has shape [rows, num_envs, ...], and
row r holds the transitions all environments produced at one collection step, so consecutive rows
of one environment are consecutive transitions (episode boundaries are marked by the stored
`terminated` / `truncated` flags). Rows at ring positions p with p % 10 == 9 are a held-out split
for the learned model's validation error.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from vebench.envs import Transition

HOLDOUT_EVERY = 10


@struct.dataclass
class Replay:
    data: Transition
    ptr: jax.Array  # next ring row to write, int32 []
    size: jax.Array  # rows filled, int32 []

    @property
    def rows(self) -> int:
        return self.data.reward.shape[0]

    @property
    def num_envs(self) -> int:
        return self.data.reward.shape[1]


def create(example: Transition, rows: int) -> Replay:
    """An empty buffer of `rows` rows shaped like `example` (leaves [num_envs, ...])."""
    data = jax.tree.map(lambda x: jnp.zeros((rows,) + x.shape, x.dtype), example)
    return Replay(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def add(replay: Replay, batch: Transition) -> Replay:
    """Write one row (leaves [num_envs, ...]), overwriting the oldest when full."""
    data = jax.tree.map(lambda buf, x: buf.at[replay.ptr].set(x), replay.data, batch)
    return Replay(data, (replay.ptr + 1) % replay.rows, jnp.minimum(replay.size + 1, replay.rows))


def _gather(replay: Replay, rows: jax.Array, envs: jax.Array) -> Transition:
    return jax.tree.map(lambda buf: buf[rows, envs], replay.data)


def sample_windows(replay: Replay, key: jax.Array, batch_size: int, length: int) -> Transition:
    """`batch_size` windows of `length` consecutive transitions of one environment.

    Leaves [batch_size, length, ...]. Windows never cross the write pointer (they are
    chronological); they may cross episode boundaries, which the flags mark. Needs
    size >= length.
    """
    row_key, env_key = jax.random.split(key)
    oldest = (replay.ptr - replay.size) % replay.rows
    start = jax.random.randint(row_key, (batch_size, 1), 0, replay.size - length + 1)
    rows = (oldest + start + jnp.arange(length)) % replay.rows
    envs = jax.random.randint(env_key, (batch_size, 1), 0, replay.num_envs)
    return _gather(replay, rows, jnp.broadcast_to(envs, rows.shape))


def sample(replay: Replay, key: jax.Array, batch_size: int) -> Transition:
    """`batch_size` transitions drawn uniformly. Leaves [batch_size, ...]."""
    return jax.tree.map(lambda x: x[:, 0], sample_windows(replay, key, batch_size, 1))


def sample_split(
    replay: Replay, key: jax.Array, shape: tuple[int, ...], holdout: bool
) -> Transition:
    """Uniform transitions from the training split (or the held-out split). Leaves [*shape, ...].

    Rows filled are ring positions [0, size); held-out rows are those with p % 10 == 9.
    """
    row_key, env_key = jax.random.split(key)
    n_holdout = replay.size // HOLDOUT_EVERY
    if holdout:
        u = jax.random.randint(row_key, shape, 0, jnp.maximum(n_holdout, 1))
        rows = u * HOLDOUT_EVERY + (HOLDOUT_EVERY - 1)
    else:
        u = jax.random.randint(row_key, shape, 0, replay.size - n_holdout)
        rows = (u // (HOLDOUT_EVERY - 1)) * HOLDOUT_EVERY + u % (HOLDOUT_EVERY - 1)
    envs = jax.random.randint(env_key, shape, 0, replay.num_envs)
    return _gather(replay, rows, envs)

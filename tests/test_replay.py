"""The ring buffer: chronological windows, wrap-around, the held-out split."""

import jax
import jax.numpy as jnp
import numpy as np

from vebench import replay as rb
from vebench.envs import Transition


def _row(t, envs=3):
    """A row whose reward encodes (time t, env e) as 10 * t + e."""
    e = jnp.arange(envs, dtype=jnp.float32)
    z = jnp.zeros((envs, 1))
    return Transition(
        obs=z,
        action=z,
        reward=10.0 * t + e,
        next_obs=z,
        terminated=jnp.zeros(envs, bool),
        truncated=jnp.zeros(envs, bool),
        q=z,
        qd=z,
        next_q=z,
        next_qd=z,
        behaviour_logp=jnp.zeros(envs),
    )


def _filled(rows, writes):
    buf = rb.create(_row(0), rows)
    for t in range(writes):
        buf = rb.add(buf, _row(t))
    return buf


def test_windows_are_consecutive_and_of_one_env_across_the_wrap():
    buf = _filled(rows=8, writes=13)  # wrapped: holds times 5..12
    assert int(buf.size) == 8 and int(buf.ptr) == 5
    w = rb.sample_windows(buf, jax.random.PRNGKey(0), 512, 4).reward
    t, e = np.asarray(w) // 10, np.asarray(w) % 10
    assert np.all(np.diff(t, axis=1) == 1)  # chronological, no jump over the write pointer
    assert np.all(e == e[:, :1])  # one environment per window
    assert t.min() == 5 and t.max() == 12
    assert set(t[:, 0]) == {5, 6, 7, 8, 9}  # every valid start is drawn


def test_sample_before_wrap_only_returns_written_rows():
    buf = _filled(rows=100, writes=7)
    r = np.asarray(rb.sample(buf, jax.random.PRNGKey(1), 1000).reward)
    assert set((r // 10).astype(int)) == set(range(7))


def test_holdout_split_is_disjoint_from_training_split():
    buf = _filled(rows=40, writes=40)
    train = np.asarray(rb.sample_split(buf, jax.random.PRNGKey(2), (4000,), False).reward) // 10
    held = np.asarray(rb.sample_split(buf, jax.random.PRNGKey(3), (400,), True).reward) // 10
    assert set(held.astype(int)) == {9, 19, 29, 39}
    assert set(train.astype(int)) == set(range(40)) - {9, 19, 29, 39}

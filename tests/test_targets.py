"""The return computations against hand-worked numbers and the paper's reductions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vebench.targets import off_policy_returns, retrace_traces, soft_value_expansion, td_target


def test_td_target_hand_worked():
    # 1 + 0.9 * 10 = 10; terminal: 1 + 0 * 10 = 1
    got = td_target(jnp.array([1.0, 1.0]), jnp.array([0.9, 0.0]), jnp.array([10.0, 10.0]))
    np.testing.assert_allclose(got, [10.0, 1.0])


def test_off_policy_returns_hand_worked():
    # K = 3. r = [1, 2, 3], discount = [0.5, 0.5, 0.5], v = [10, 20, 30], q = [4, 5], c = [1, 0.5]
    # G_2 = 3 + 0.5 * 30                         = 18
    # G_1 = 2 + 0.5 * (20 - 0.5*5 + 0.5*18)      = 2 + 0.5 * 26.5 = 15.25
    # G_0 = 1 + 0.5 * (10 - 1*4 + 1*15.25)       = 1 + 0.5 * 21.25 = 11.625
    got = off_policy_returns(
        jnp.array([4.0, 5.0]),
        jnp.array([10.0, 20.0, 30.0]),
        jnp.array([1.0, 2.0, 3.0]),
        jnp.array([0.5, 0.5, 0.5]),
        jnp.array([1.0, 0.5]),
    )
    np.testing.assert_allclose(got, [11.625, 15.25, 18.0])


def test_off_policy_returns_batched_leading_axes():
    key = jax.random.PRNGKey(0)
    ks = jax.random.split(key, 5)
    shape = (3, 2)
    q = jax.random.normal(ks[0], shape + (3,))
    v = jax.random.normal(ks[1], shape + (4,))
    r = jax.random.normal(ks[2], shape + (4,))
    d = jax.random.uniform(ks[3], shape + (4,))
    c = jax.random.uniform(ks[4], shape + (3,))
    got = off_policy_returns(q, v, r, d, c)
    assert got.shape == shape + (4,)
    single = off_policy_returns(q[1, 0], v[1, 0], r[1, 0], d[1, 0], c[1, 0])
    np.testing.assert_allclose(got[1, 0], single, rtol=1e-6)


def test_length_one_window_is_the_td_target():
    # H = 0: one transition, G_0 = r_1 + discount_1 v_1 (the SAC target).
    got = off_policy_returns(
        jnp.zeros((2, 0)),
        jnp.array([[3.0], [4.0]]),
        jnp.array([[1.0], [2.0]]),
        jnp.array([[0.9], [0.0]]),
        jnp.zeros((2, 0)),
    )
    np.testing.assert_allclose(got[:, 0], [1.0 + 0.9 * 3.0, 2.0])


def test_retrace_with_unit_traces_is_the_h_step_soft_target():
    # On-policy (c = 1) and v_t = q_t - alpha log pi_t: Retrace == the paper's Q^H (eq. n_step_q).
    key = jax.random.split(jax.random.PRNGKey(1), 4)
    K, alpha, gamma = 6, 0.2, 0.95
    r = jax.random.normal(key[0], (K,))
    q = jax.random.normal(key[1], (K,))  # Q(s_t, a_t), t = 1..K (last: V's sample)
    logp = jax.random.normal(key[2], (K,))  # log pi(a_t|s_t), t = 1..K
    v = q - alpha * logp
    d = jnp.full((K,), gamma)
    retrace = off_policy_returns(q[:-1], v, r, d, jnp.ones(K - 1))[0]
    explicit = soft_value_expansion(r, d, -alpha * logp[:-1], v[-1])
    # And by hand: r_1 + sum_t gamma^t (r_{t+1} - alpha logp_t) + gamma^K v_K.
    by_hand = (
        r[0] + sum(gamma**t * (r[t] - alpha * logp[t - 1]) for t in range(1, K)) + gamma**K * v[-1]
    )
    np.testing.assert_allclose(retrace, explicit, rtol=1e-5)
    np.testing.assert_allclose(retrace, by_hand, rtol=1e-5)


def test_terminal_cuts_the_sum():
    # Terminal after the 2nd transition: discount_2 = 0, so r_3, v_2, v_3 must not count.
    # G_0 = 1 + 0.9 * (v_1 - q_1 + G_1), G_1 = 2 + 0 * (...) = 2  ->  1 + 0.9 * (5 - 4 + 2) = 3.7
    got = off_policy_returns(
        jnp.array([4.0, 7.0]),
        jnp.array([5.0, 1e3, 1e3]),
        jnp.array([1.0, 2.0, 1e3]),
        jnp.array([0.9, 0.0, 0.9]),
        jnp.array([1.0, 1.0]),
    )
    np.testing.assert_allclose(got[:2], [3.7, 2.0])


def test_zero_traces_give_one_step_targets():
    # c = 0 everywhere: every G_t is the one-step target r_{t+1} + discount_{t+1} v_{t+1}.
    r, v, d = jnp.array([1.0, 2.0, 3.0]), jnp.array([4.0, 5.0, 6.0]), jnp.array([0.5, 0.9, 0.1])
    got = off_policy_returns(jnp.array([100.0, 100.0]), v, r, d, jnp.zeros(2))
    np.testing.assert_allclose(got, r + d * v)


def test_retrace_traces():
    log_pi = jnp.log(jnp.array([0.5, 2.0, 1.0]))
    log_mu = jnp.log(jnp.array([1.0, 1.0, 1.0]))
    got = retrace_traces(log_pi, log_mu, jnp.array([False, False, True]), lambda_=0.9)
    np.testing.assert_allclose(got, [0.45, 0.9, 0.0], rtol=1e-6)


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="K-1"):
        off_policy_returns(jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), jnp.zeros(2))

"""Learning check (slow): SAC H = 0 on InvertedPendulum at the paper's 10,000-step budget.

Three seeds as one vmapped program, the `paper` variant (the authors' cart-pole, 250 agent steps
of reward 1: the maximum return is 250). Measured on a 2-core CPU shared with other jobs: final
returns 233.6 / 246.4 / 213.1 (median 233.6), best 233.6 / 246.4 / 223.3, about 6 minutes; a
policy that does not balance falls within 8 agent steps (returns near 8). The thresholds leave
room for run-to-run differences across machines while still failing for an agent that does not
learn. It compiles with XLA's full optimizations, as a user's run (the other tests do not:
conftest.py).
"""

import numpy as np
import pytest

from vebench.spec import RunSpec
from vebench.train import make_train

MAXIMUM = 250.0


@pytest.mark.slow
def test_sac_learns_inverted_pendulum(optimized_compilation):
    result = make_train(RunSpec(env="inverted_pendulum", agent="sac")).train([0, 1, 2])
    final = result.metrics["eval_return"][-1]
    best = result.metrics["eval_return"].max(axis=0)
    print("final returns", final, "best", best)
    assert np.median(final) >= 0.7 * MAXIMUM, final
    assert np.all(best >= 0.8 * MAXIMUM), best
    assert not result.metrics["diverged"].any()

"""Learning check (slow): SAC H = 0 on InvertedPendulum at the paper's 10,000-step budget.

Three seeds as one vmapped program. The maximum return is 1000 (250 agent steps x 4 control steps
x reward 1). Measured on a 2-core CPU: final returns 608 / 787 / 883 (median 787), about 4-7
minutes. The thresholds leave room for run-to-run differences across machines while still
failing for an agent that does not learn (brax's own SAC trainer ends at 30-50 here).
"""

import numpy as np
import pytest

from vebench.spec import RunSpec
from vebench.train import make_train


@pytest.mark.slow
def test_sac_learns_inverted_pendulum():
    result = make_train(RunSpec(env="inverted_pendulum", agent="sac")).train([0, 1, 2])
    final = result.metrics["eval_return"][-1]
    best = result.metrics["eval_return"].max(axis=0)
    print("final returns", final, "best", best)
    assert np.median(final) >= 650, final
    assert np.all(best >= 700), best
    assert not result.metrics["diverged"].any()

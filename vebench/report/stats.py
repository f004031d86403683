"""Statistics over seeds, as functions of arrays.

The point estimate is the interquartile mean (IQM: the mean of the middle 50% of the values,
`scipy.stats.trim_mean(x, 0.25)`), which is robust to one outlying seed yet uses more of the data
than the median (Agarwal et al., 2021, "Deep RL at the edge of the statistical precipice"). With
fewer than four seeds nothing is trimmed and the IQM is the mean. Intervals are 95% percentile
bootstrap intervals over seeds from `scipy.stats.bootstrap`; several samples (one per
configuration) are resampled independently, so a statistic of several configurations (a
difference of IQMs, say) gets an interval too. With fewer than two values in a sample there is no
interval (NaN), and the callers report "not enough data".
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 2000
SEED = 0  # the bootstrap's own randomness is fixed: a report is a function of its results


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A point estimate with its confidence interval and the smallest sample size behind it."""

    value: float
    lo: float
    hi: float
    n: int

    @property
    def has_interval(self) -> bool:
        return bool(np.isfinite(self.lo) and np.isfinite(self.hi))

    def text(self, digits: int = 1) -> str:
        if not self.has_interval:
            return f"{self.value:.{digits}f} (n={self.n}, no CI)"
        return f"{self.value:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean along `axis`."""
    return stats.trim_mean(np.asarray(x, float), 0.25, axis=axis)


def bootstrap(samples: Sequence[np.ndarray], statistic: Callable[..., np.ndarray]) -> Estimate:
    """`statistic(*samples)` with a 95% percentile bootstrap interval.

    samples: 1-D arrays (NaNs dropped), resampled independently. statistic: takes one array per
    sample with the values on the last axis (and any leading batch axes) and reduces that axis.
    """
    samples = [np.asarray(s, float)[np.isfinite(np.asarray(s, float))] for s in samples]
    n = min((len(s) for s in samples), default=0)
    if n == 0:
        return Estimate(float("nan"), float("nan"), float("nan"), 0)
    value = float(statistic(*samples))
    if n < 2:
        return Estimate(value, float("nan"), float("nan"), n)
    if all(np.ptp(s) == 0 for s in samples):   # no spread: the bootstrap distribution is a point
        return Estimate(value, value, value, n)
    result = stats.bootstrap(tuple(samples), lambda *xs, axis=-1: statistic(*xs),
                             n_resamples=RESAMPLES, vectorized=True,
                             axis=-1, confidence_level=CONFIDENCE,
                             method="percentile", rng=np.random.default_rng(SEED))
    ci = result.confidence_interval
    return Estimate(value, float(ci.low), float(ci.high), n)


def iqm_ci(x: np.ndarray) -> Estimate:
    """IQM of `x` over seeds with its bootstrap interval."""
    return bootstrap([x], lambda a: iqm(a))


def iqm_difference(a: np.ndarray, b: np.ndarray) -> Estimate:
    """IQM(a) - IQM(b), a and b independent samples (different configurations)."""
    return bootstrap([a, b], lambda x, y: iqm(x) - iqm(y))


def area_under_curve(steps: np.ndarray, values: np.ndarray) -> float:
    """Trapezoidal area under values(steps), divided by the span of steps: the mean of the
    curve over training, in the units of `values`. One point: that point's value."""
    steps, values = np.asarray(steps, float), np.asarray(values, float)
    order = np.argsort(steps)
    steps, values = steps[order], values[order]
    if len(steps) == 1 or steps[-1] == steps[0]:
        return float(values.mean())
    return float(np.trapezoid(values, steps) / (steps[-1] - steps[0]))

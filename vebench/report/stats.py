"""Statistics over seeds, as functions of arrays.

The point estimate is the interquartile mean (IQM: the mean of the middle 50% of the values,
`scipy.stats.trim_mean(x, 0.25)`), which is robust to one outlying seed yet uses more of the data
than the median (Agarwal et al., 2021, "Deep RL at the edge of the statistical precipice"). With
fewer than four seeds nothing is trimmed and the IQM is the mean.

Three interval methods. `bootstrap` (95% percentile bootstrap over seeds, `scipy.stats.bootstrap`,
samples resampled independently) draws the figures' error bars and the summary table.
`blocked_contrast` is what the claims test with: a linear combination of IQMs of configurations
run on the same seeds, with the t interval of Yuen's test for dependent trimmed means. Every
configuration trains seed s from `PRNGKey(s)` (`vebench/train.py`), so seed s of one
configuration shares its network initialisation, first states and noise with seed s of another.
Their outcomes can correlate (on DDPG InvertedPendulum one seed fails at every H), and an
interval that assumes independent samples is then too narrow for some contrasts and too wide
for others. `contrast` is that independent-samples interval (Yuen-Welch), for configurations on
independent seeds. At 3 seeds the percentile bootstrap has 10 distinct resamples and covers
74-85% in simulation; the two t intervals cover 93-98% where their assumptions hold, and the
independent one 84-87% where seed effects are shared (tests/test_claims_statistics.py).
`holm` is Holm's step-down correction. With fewer than two values in a sample there is no
interval (NaN), and the callers report "not enough data".
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
RESAMPLES = 2000
SEED = 0  # the bootstrap's own randomness is fixed: a report is a function of its results


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A point estimate with its confidence interval and the sample size behind it (the
    smallest sample's; for `blocked_contrast` the seeds common to every configuration); `se`
    and `df` where the interval is a t interval, NaN otherwise."""

    value: float
    lo: float
    hi: float
    n: int
    se: float = float("nan")
    df: float = float("nan")

    def p_above(self, threshold: float) -> float:
        """One-sided p-value of H0: true value <= threshold (small: the value is above it)."""
        if not (np.isfinite(self.se) and np.isfinite(self.df)):
            return float("nan")
        if self.se == 0:
            return 0.0 if self.value > threshold else 1.0
        return float(stats.t.sf((self.value - threshold) / self.se, self.df))

    def p_below(self, threshold: float) -> float:
        """One-sided p-value of H0: true value >= threshold (small: the value is below it)."""
        if not (np.isfinite(self.se) and np.isfinite(self.df)):
            return float("nan")
        if self.se == 0:
            return 0.0 if self.value < threshold else 1.0
        return float(stats.t.cdf((self.value - threshold) / self.se, self.df))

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
    if all(np.ptp(s) == 0 for s in samples):  # no spread: the bootstrap distribution is a point
        return Estimate(value, value, value, n)
    result = stats.bootstrap(
        tuple(samples),
        lambda *xs, axis=-1: statistic(*xs),
        n_resamples=RESAMPLES,
        vectorized=True,
        axis=-1,
        confidence_level=CONFIDENCE,
        method="percentile",
        rng=np.random.default_rng(SEED),
    )
    ci = result.confidence_interval
    return Estimate(value, float(ci.low), float(ci.high), n)


def iqm_ci(x: np.ndarray) -> Estimate:
    """IQM of `x` over seeds with its bootstrap interval."""
    return bootstrap([x], lambda a: iqm(a))


def iqm_difference(a: np.ndarray, b: np.ndarray) -> Estimate:
    """IQM(a) - IQM(b), a and b independent samples (different configurations)."""
    return bootstrap([a, b], lambda x, y: iqm(x) - iqm(y))


TRIM = 0.25  # the IQM trims 25% at each end


def trimmed_mean_se(x: np.ndarray, sd: float | None = None) -> tuple[float, float, float]:
    """(25%-trimmed mean, its standard error, degrees of freedom) of one sample, as in Yuen's
    (1974) test: se^2 = (n - 1) s_w^2 / (h (h - 1)) with s_w^2 the variance of the sample
    winsorized at the trimmed ends, g = floor(0.25 n) values trimmed per end, h = n - 2g, and
    df = h - 1. With n < 4 nothing is trimmed: the mean, its standard error, df n - 1.
    sd: a standard deviation from elsewhere to use for s_w (the sample's own degrees of freedom
    are kept: conservative, since `sd` may rest on more)."""
    x = np.sort(np.asarray(x, float))
    se, df = yuen_se(winsorized_sd(x) if sd is None else sd, len(x))
    return float(iqm(x)), se, df


def borrowed_sd(sample: np.ndarray, sd: float) -> float | None:
    """`sd` where `sample` has no spread of its own (all values equal) and `sd` is a usable
    spread from elsewhere (finite, > 0); None where the sample keeps its own."""
    return sd if np.ptp(sample) == 0 and np.isfinite(sd) and sd > 0 else None


def winsorized_columns(values: np.ndarray) -> np.ndarray:
    """values: [S seeds, K configurations]; each column winsorized at the ends the IQM trims
    (g = floor(0.25 S) values per end, in the column's own order), rows kept in seed order."""
    values = np.asarray(values, float)
    s = values.shape[0]
    g = int(np.floor(TRIM * s))
    ordered = np.sort(values, axis=0)
    return np.clip(values, ordered[g], ordered[s - 1 - g])


def winsorized_sd(x: np.ndarray) -> float:
    """Standard deviation (ddof 1) of `x` winsorized at the ends the IQM trims (g = floor(0.25
    n) values per end); NaN with fewer than two values."""
    x = np.asarray(x, float)
    if len(x) < 2:
        return float("nan")
    return float(np.std(winsorized_columns(x[:, None]), ddof=1))


def yuen_se(sd: float, n: int) -> tuple[float, float]:
    """(standard error, degrees of freedom) of the 25%-trimmed mean of n values whose winsorized
    standard deviation is `sd` (Yuen, 1974): se^2 = (n - 1) sd^2 / (h (h - 1)), df = h - 1, with
    h = n - 2 floor(0.25 n) values kept; se 0 when h < 2."""
    h = n - 2 * int(np.floor(TRIM * n))
    se = float(np.sqrt((n - 1) * sd**2 / (h * (h - 1)))) if h > 1 else 0.0
    return se, float(h - 1)


def welch_df(terms: np.ndarray, dfs: np.ndarray) -> float:
    """Welch-Satterthwaite degrees of freedom of a sum of variance terms (w_k se_k)^2 with
    their own degrees of freedom; terms of zero variance do not count. terms, dfs: [K]."""
    used = terms > 0
    return float(terms.sum()) ** 2 / float(np.sum(terms[used] ** 2 / dfs[used]))


def contrast(
    samples: Sequence[np.ndarray],
    weights: Sequence[float],
    no_spread_sd: Sequence[float] | None = None,
) -> Estimate:
    """sum_k w_k IQM(sample_k) over independent samples, with a 95% Yuen-Welch t interval: the
    trimmed means' standard errors combined as sqrt(sum w_k^2 se_k^2), degrees of freedom by
    Welch-Satterthwaite. For two samples and weights (1, -1) this is Yuen's (1974) interval for
    a difference of trimmed means (scipy.stats.ttest_ind(trim=0.25, equal_var=False)). NaNs
    are dropped; with fewer than two values in a sample there is no interval.

    no_spread_sd: per sample, the standard deviation to use where the sample's values are all
    equal (NaN: none). Such a sample (three seeds at a return's ceiling, say) says nothing about
    its spread, and its own zero would make the interval too narrow, down to zero width. Where
    every term's spread is still zero there is no interval."""
    samples = [np.asarray(s, float)[np.isfinite(np.asarray(s, float))] for s in samples]
    n = min((len(s) for s in samples), default=0)
    if n == 0:
        return Estimate(float("nan"), float("nan"), float("nan"), 0)
    fallback = [float("nan")] * len(samples) if no_spread_sd is None else list(no_spread_sd)
    parts = [
        (float(s.mean()), np.nan, np.nan) if len(s) < 2 else trimmed_mean_se(s, borrowed_sd(s, sd))
        for s, sd in zip(samples, fallback, strict=True)
    ]
    value = float(sum(w * m for w, (m, _, _) in zip(weights, parts, strict=True)))
    if n < 2:
        return Estimate(value, float("nan"), float("nan"), n)
    terms = np.array([(w * se) ** 2 for w, (_, se, _) in zip(weights, parts, strict=True)])
    dfs = np.array([df for _, _, df in parts])
    var = float(terms.sum())
    if var == 0:
        if no_spread_sd is not None:  # spread asked for and none found anywhere: no interval
            return Estimate(value, float("nan"), float("nan"), n)
        return Estimate(value, value, value, n, 0.0, float(dfs.min()))
    df = welch_df(terms, dfs)
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, df)) * np.sqrt(var)
    return Estimate(value, value - half, value + half, n, float(np.sqrt(var)), df)


def common_seeds(values: np.ndarray) -> np.ndarray:
    """values: [S, K] (or [S]: one configuration) -> [S', K], the rows (seeds) finite in every
    column; a seed missing in one configuration leaves every contrast of it."""
    values = np.asarray(values, float)
    values = values[:, None] if values.ndim == 1 else values
    return values[np.isfinite(values).all(axis=1)]


def _blocked_unit_variance(
    values: np.ndarray, weights: np.ndarray, no_spread_sd: Sequence[float] | None
) -> float:
    """w' C w, with C the covariance (ddof 1) over seeds of the winsorized columns, where a
    column without spread (all seeds equal) takes its no_spread_sd^2 as its variance (and no
    covariance: it shows none). values: [S, K] with S >= 2."""
    cov = np.atleast_2d(np.cov(winsorized_columns(values), rowvar=False, ddof=1))
    for k, sd in enumerate(no_spread_sd if no_spread_sd is not None else ()):
        if (borrowed := borrowed_sd(values[:, k], sd)) is not None:
            cov[k, k] = borrowed**2
    return float(weights @ cov @ weights)


def blocked_contrast(
    values: np.ndarray, weights: Sequence[float], no_spread_sd: Sequence[float] | None = None
) -> Estimate:
    """sum_k w_k IQM(values[:, k]) for K configurations run on common seeds, with the 95% t
    interval of Yuen's test for dependent trimmed means (Wilcox, 2012, "Introduction to robust
    estimation and hypothesis testing", linear contrasts of dependent groups): se^2 =
    (S - 1) w' C w / (h (h - 1)), C the covariance over seeds of the columns each winsorized at
    the trimmed ends, h = S - 2 floor(S / 4) values kept, df = h - 1. With S < 4 nothing is
    trimmed, and this is the one-sample t interval of the per-seed contrasts sum_k w_k
    values[s, k] (for two columns and weights (1, -1): `scipy.stats.ttest_rel`'s). The
    seeds' shared randomness is in C, whatever its sign.

    values: [S seeds, K configurations], row s the scores of seed s; a row with a NaN is left
    out (the seed is not common to every configuration). no_spread_sd: per configuration, the
    standard deviation to use where its scores are all equal (NaN: none), as in `contrast`.
    Where the contrast still has no spread there is no interval, or with no_spread_sd None a
    zero-width one."""
    values = common_seeds(values)
    n = values.shape[0]
    w = np.asarray(weights, float)
    if n == 0:
        return Estimate(float("nan"), float("nan"), float("nan"), 0)
    value = float(w @ iqm(values, axis=0))
    if n < 2:
        return Estimate(value, float("nan"), float("nan"), n)
    se, df = yuen_se(np.sqrt(max(_blocked_unit_variance(values, w, no_spread_sd), 0.0)), n)
    if se == 0:
        if no_spread_sd is not None:  # spread asked for and none found anywhere: no interval
            return Estimate(value, float("nan"), float("nan"), n)
        return Estimate(value, value, value, n, 0.0, df)
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, df)) * se
    return Estimate(value, value - half, value + half, n, se, df)


POWER = 0.8  # the conventional power of a planned experiment
MAX_PLANNED_SEEDS = 100


def seeds_for_power(
    values: np.ndarray,
    weights: Sequence[float],
    kind: str,
    threshold: float,
    no_spread_sd: Sequence[float] | None = None,
    power: float = POWER,
    min_n: int = 2,
    max_n: int = MAX_PLANNED_SEEDS,
) -> int | None:
    """The fewest seeds n >= min_n per configuration (the same seeds for every configuration,
    as a study runs them) at which the test `blocked_contrast` makes would reach a verdict with
    probability `power`, if the true contrast and the configurations' covariance over seeds
    were the ones observed: the smallest n with |value - bound| / se(n) >= t(0.975, h - 1) +
    t(power, h - 1), the standard approximation for a one-sided t test, where se(n)^2 =
    (n - 1) w' C w / (h (h - 1)) (`blocked_contrast`) and h = n - 2 floor(n / 4). The trimmed
    mean keeps h values, so se(n) is not monotone (n = 4 keeps 2 of 4): a larger n than the
    one returned may fall short.

    values: [S seeds, K configurations], as `blocked_contrast` takes them. kind 'above' /
    'below' tests against `threshold` on the side the observed value lies on (support or
    contradiction alike); 'within' (|contrast| <= threshold) against the nearer of
    +-threshold. None when no n <= max_n is enough, when the value sits on the bound, or when
    the contrast has no spread to project (fewer than two common seeds, or none and no
    no_spread_sd)."""
    values = common_seeds(values)
    if values.shape[0] < 2:
        return None
    w = np.asarray(weights, float)
    unit_variance = _blocked_unit_variance(values, w, no_spread_sd)
    value = float(w @ iqm(values, axis=0))
    bound = threshold
    if kind == "within":
        bound = threshold if abs(value - threshold) < abs(value + threshold) else -threshold
    gap = abs(value - bound)
    if gap == 0 or not unit_variance > 0:
        return None
    for n in range(min_n, max_n + 1):
        se, df = yuen_se(np.sqrt(unit_variance), n)
        need = stats.t.ppf(0.5 + CONFIDENCE / 2, df) + stats.t.ppf(power, df)
        if gap / se >= need:
            return n
    return None


def holm(p_values: Sequence[float], alpha: float) -> list[bool]:
    """Holm's (1979) step-down procedure: which hypotheses are rejected with the family-wise
    error rate at most `alpha`. NaN p-values are never rejected and do not count."""
    p = np.asarray(p_values, float)
    valid = np.flatnonzero(np.isfinite(p))
    order = valid[np.argsort(p[valid])]
    rejected = np.zeros(len(p), bool)
    m = len(order)
    for rank, i in enumerate(order):
        if p[i] > alpha / (m - rank):
            break
        rejected[i] = True
    return rejected.tolist()


def area_under_curve(steps: np.ndarray, values: np.ndarray) -> float:
    """Trapezoidal area under values(steps), divided by the span of steps: the mean of the
    curve over training, in the units of `values`. One point: that point's value."""
    steps, values = np.asarray(steps, float), np.asarray(values, float)
    order = np.argsort(steps)
    steps, values = steps[order], values[order]
    if len(steps) == 1 or steps[-1] == steps[0]:
        return float(values.mean())
    return float(np.trapezoid(values, steps) / (steps[-1] - steps[0]))

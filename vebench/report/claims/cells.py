"""One cell's test and a claim's pooled test: what a cell compares (`Comparison`), its estimate
and verdict (`evaluate` -> `Cell`), the claim's one test over its cells (`pooled`), the seeds a
test would need (`planned_seeds`) and the Holm counts. The method is in the package docstring."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pandas as pd

from vebench.report import stats

SCORES = {"final": "final return", "auc": "mean return over training"}


TARGET_SCORE = "target statistics"  # claim 7's cells: no return score


MARGIN = 0.1


ALPHA = 0.025  # per direction: a 95% two-sided interval on one side of the threshold


MIN_SEEDS = 3  # the smallest n at which the interval covered >= 90% in every simulated world


CONFIG = ["setting", "agent", "expansion", "model", "particles", "horizon"]


CLAIMS = {
    1: "Return gains shrink with each additional step of the horizon H (CE, Retrace)",
    2: "The oracle model is only marginally better than the learned model at equal H",
    3: "Model-based critic expansion is only marginally better than model-free Retrace",
    4: "Actor expansion degrades at long horizons, even with the oracle",
    5: "DDPG shows the same pattern, so target variance is not the cause",
    6: "More particles do not change the picture",
    7: "Target variance grows with H while the target mean barely moves",
    8: "Actor expansion's actor-gradient spread grows with H; the critic's gradients stay flat",
    9: "The H-step target gets closer to the Monte-Carlo return with H (Wasserstein distance)",
    10: "Model-free Retrace is faster in wall-clock time than critic expansion at H = 5",
}


# Claims whose cells compare per-run diagnostics, not returns: one score each.
DIAGNOSTIC_CLAIMS = {
    7: TARGET_SCORE,
    8: "gradient statistics",
    9: TARGET_SCORE,
    10: "training time",
}


@dataclasses.dataclass(frozen=True)
class Comparison:
    """What a cell tests: sum_k weight_k IQM(config_k) against `threshold`.

    kind: 'above' (the claim holds when the contrast exceeds the threshold), 'below', or
    'within' (|contrast| <= threshold). scale: the setting's return scale, for pooling."""

    claim: int
    where: str
    statistic: str
    terms: tuple[tuple[tuple, float], ...]
    kind: str
    threshold: float
    scale: float


@dataclasses.dataclass(frozen=True)
class Cell:
    claim: int
    where: str
    statistic: str
    estimate: stats.Estimate
    verdict: str
    score: str = TARGET_SCORE  # a name in SCORES' values, for claims 1-6
    p_support: float = float("nan")
    p_contradict: float = float("nan")
    diverged: int = 0  # runs of the cell's configurations that diverged
    note: str = ""  # e.g. claim 1's peak H
    comparison: Comparison | None = None
    samples: dict | None = None  # config key -> its scores by seed, for the pooled test
    part: str = ""  # claims of two halves (7, 8): which half; each half is pooled on its own
    spread: dict | None = None  # `pooled_sd` of the cell's score, for the pooled test


def p_values(est: stats.Estimate, kind: str, threshold: float) -> tuple[float, float]:
    """One-sided p-values (support, contradict) of a t-interval estimate against the claim's
    threshold. 'within' is two one-sided tests (support: both sides inside; contradict: either
    side outside, Bonferroni over the two)."""
    if kind == "above":
        return est.p_above(threshold), est.p_below(threshold)
    if kind == "below":
        return est.p_below(threshold), est.p_above(threshold)
    support = max(est.p_above(-threshold), est.p_below(threshold))
    contradict = min(1.0, 2 * min(est.p_above(threshold), est.p_below(-threshold)))
    return support, contradict


def verdict_of(est: stats.Estimate, p_support: float, p_contradict: float) -> str:
    if est.n < MIN_SEEDS:
        return f"too few seeds (n = {est.n})"
    if p_support < ALPHA:
        return "supported"
    if p_contradict < ALPHA:
        return "contradicted"
    return "inconclusive"


def seed_matrix(samples: dict, keys: Sequence[tuple]) -> np.ndarray:
    """[S, K]: column k the scores of configuration keys[k], row s those of the s-th seed (in
    seed order) of the S seeds every configuration has a finite score for. samples: config key
    -> scores indexed by seed (a plain array: its i-th value is seed i's)."""
    columns = [pd.Series(samples[k], dtype=float).rename(i) for i, k in enumerate(keys)]
    return stats.common_seeds(pd.concat(columns, axis=1, join="inner").sort_index().to_numpy())


def _finite(values) -> np.ndarray:
    v = np.asarray(values, float)
    return v[np.isfinite(v)]


def pooled_sd(scores: dict[tuple, pd.Series]) -> dict[tuple, float]:
    """(setting, agent) -> the pooled within-configuration standard deviation of its
    configurations' scores, sqrt(sum_k (n_k - 1) s_k^2 / sum_k (n_k - 1)) over those with two or
    more finite scores (those without spread count, with s_k = 0): the spread a configuration
    of this agent on this setting has, for a configuration whose seeds all score the same
    (`stats.blocked_contrast`'s no_spread_sd). NaN without such configurations."""
    sums: dict[tuple, list[float]] = {}
    for key, values in scores.items():
        v = _finite(values)
        if len(v) >= 2:
            acc = sums.setdefault(key[:2], [0.0, 0.0])
            acc[0] += (len(v) - 1) * float(np.var(v, ddof=1))
            acc[1] += len(v) - 1
    return {group: float(np.sqrt(ss / dof)) for group, (ss, dof) in sums.items()}


def _no_spread_sd(keys, spread: dict[tuple, float] | None) -> list[float] | None:
    if spread is None:
        return None
    return [spread.get(k[:2], float("nan")) for k in keys]


def _no_spread_note(keys, values: np.ndarray, spread: dict[tuple, float] | None) -> str:
    """Which of a contrast's configurations have no spread on its common seeds (values: the
    [S, K] `seed_matrix` the statistic is computed on, S >= 2), and whose spread they use."""
    if spread is None or len(values) < 2:
        return ""
    flat = [k for k, column in zip(keys, values.T, strict=True) if np.ptp(column) == 0]
    if not flat:
        return ""
    groups = sorted({k[:2] for k in flat})
    used = "; ".join(
        f"{a.upper()} on {s}: sd {spread.get((s, a), float('nan')):.3g}" for s, a in groups
    )
    return (
        f"{len(flat)} of {len(keys)} configurations without spread (all common seeds equal) use "
        f"the pooled spread of their agent's configurations ({used})"
    )


def _same_note(est: stats.Estimate, where: str) -> str:
    """Where a contrast has seeds but no interval: it is the same on every common seed. Names
    the cell, as a claim's reason quotes its first cell note."""
    if est.n < 2 or est.has_interval:
        return ""
    return (
        f"the contrast of {where} is {est.value:.3g} on each of its {est.n} common seeds: "
        "no spread, no interval"
    )


def evaluate(c: Comparison, scores, diverged, score: str, spread=None) -> Cell:
    """The cell of comparison `c`. spread: `pooled_sd(scores)`, for configurations whose seeds
    all score the same (None: their zero spread is used as it is)."""
    keys = [k for k, _ in c.terms]
    values = seed_matrix(scores, keys)
    est = stats.blocked_contrast(values, [w for _, w in c.terms], _no_spread_sd(keys, spread))
    p_support, p_contradict = p_values(est, c.kind, c.threshold)
    return Cell(
        c.claim,
        c.where,
        c.statistic,
        est,
        verdict_of(est, p_support, p_contradict),
        score,
        p_support,
        p_contradict,
        sum(diverged.get(k, 0) for k, _ in c.terms),
        note="; ".join(
            n for n in (_no_spread_note(keys, values, spread), _same_note(est, c.where)) if n
        ),
        comparison=c,
        samples={k: scores[k] for k, _ in c.terms},
        spread=spread,
    )


def pooled(cells: list[Cell]) -> Cell | None:
    """The claim's one test: the mean over its cells (with enough seeds) of contrast / scale,
    each oriented so that the claim holds above its threshold ('below' cells negated; a claim
    of 'within' cells stays 'within'), against the mean oriented threshold. None without such
    cells."""
    usable = [c for c in cells if c.comparison is not None and c.estimate.n >= MIN_SEEDS]
    if not usable:
        return None
    within = all(c.comparison.kind == "within" for c in usable)
    if not within and any(c.comparison.kind == "within" for c in usable):
        raise ValueError("a claim cannot pool 'within' cells with one-sided ones")
    weights: dict[tuple, float] = {}
    scores = {k: v for c in usable for k, v in c.samples.items()}
    thresholds = []
    for c in usable:
        sign = -1.0 if c.comparison.kind == "below" else 1.0
        for key, w in c.comparison.terms:
            weights[key] = weights.get(key, 0.0) + sign * w / c.comparison.scale / len(usable)
        thresholds.append(sign * c.comparison.threshold / c.comparison.scale)
    keys = list(weights)
    spread = usable[0].spread
    est = stats.blocked_contrast(
        seed_matrix(scores, keys), [weights[k] for k in keys], _no_spread_sd(keys, spread)
    )
    threshold = float(np.mean(thresholds))
    kind = "within" if within else "above"
    p_support, p_contradict = p_values(est, kind, threshold)
    where = f"pooled over {len(usable)} cell{'s' if len(usable) > 1 else ''}"
    statistic = f"mean of the oriented contrast / return scale ({kind} {threshold:.3g})"
    terms = tuple((k, weights[k]) for k in keys)
    return Cell(
        usable[0].claim,
        where,
        statistic,
        est,
        verdict_of(est, p_support, p_contradict),
        usable[0].score,
        p_support,
        p_contradict,
        sum(c.diverged for c in usable),
        comparison=Comparison(usable[0].claim, where, statistic, terms, kind, threshold, 1.0),
        samples=scores,
        spread=spread,
        part=usable[0].part,
    )


def planned_seeds(cell: Cell) -> int | None:
    """Seeds per configuration at which the cell's test would reach a verdict with 80% power
    if the observed contrast and spreads were the truth (`stats.seeds_for_power`); None where
    no n up to `stats.MAX_PLANNED_SEEDS` would, or the cell has no contrast to project."""
    c = cell.comparison
    if c is None or cell.samples is None:
        return None
    keys = [k for k, _ in c.terms]
    return stats.seeds_for_power(
        seed_matrix(cell.samples, keys),
        [w for _, w in c.terms],
        c.kind,
        c.threshold,
        _no_spread_sd(keys, cell.spread),
        min_n=MIN_SEEDS,
    )


def holding_cells(cells: list[Cell]) -> tuple[list[Cell], list[Cell]]:
    """(the cells that support the claim on their own, those that contradict it) after Holm's
    correction, each family the cells with at least `MIN_SEEDS` seeds."""
    usable = [c for c in cells if c.estimate.n >= MIN_SEEDS]
    support = stats.holm([c.p_support for c in usable], ALPHA)
    contradict = stats.holm([c.p_contradict for c in usable], ALPHA)
    return (
        [c for c, held in zip(usable, support, strict=True) if held],
        [c for c, held in zip(usable, contradict, strict=True) if held],
    )

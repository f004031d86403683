"""The paper's conclusions, each tested on the results with one verdict per claim.

A claim is tested in *cells* (an environment setting and a method). Each cell is a linear contrast
of the interquartile means (IQM) of configurations, with the 95% t interval of Yuen's test for
dependent trimmed means (`stats.blocked_contrast`). Dependent, because every configuration trains
seed s from the same `PRNGKey(s)`: the seed is a block shared by all configurations, and a contrast
is computed seed by seed, over the seeds every configuration in it has. Its coverage was checked by
simulation at 3, 5 and 9 seeds for normal, skewed, heavy-tailed and collapsing returns, and for
normal and heavy-tailed ones with a seed effect shared between configurations
(tests/test_claims_statistics.py; the independent-samples interval falls below 90% where it is
shared, and the percentile bootstrap covers 74-85% at 3 seeds). Claims 1-6 are tested twice, on two
scores of a run (`SCORES`): its final return and its mean return over training (AUC), where faster
learning shows when every method ends near the maximum. Diverged runs enter by the diverged-run rule
(`data.scores`) and every cell counts them. A configuration whose seeds all score the same (three
DDPG seeds at the return's ceiling) has no spread of its own to put in the interval, and zero would
make the interval zero wide; it takes the pooled within-configuration spread of its agent on its
setting (`pooled_sd`), and the cell's note says so.

One verdict per claim, that does not drift with the number of cells: the claim's *pooled* test.
Each cell's contrast is divided by its setting's return scale (the largest |IQM| of any
configuration there), the cells are averaged, and the average (itself a linear contrast of the
same configurations on the same seeds, so with its own interval) is tested against the
claim's threshold: 'supported' when the 95% interval lies on the claim's side, 'contradicted'
when it lies on the other side, 'inconclusive' when it straddles it. Settings where the claim
holds narrow that interval; they cannot turn a supported claim into anything else except by the
interval's own 2.5% error. With fewer than `MIN_SEEDS` seeds in a configuration a cell is 'too
few seeds (n = k)' and leaves the pool. Each cell is also flagged when it supports (or
contradicts) the claim on its own after Holm's correction over the claim's cells (family-wise
error 2.5% per direction): the table says how many cells do, which is detail, not the verdict.

Thresholds: claims that say "marginal" or "on par" use `MARGIN` times the setting's return scale
(10%), so they mean the same on InvertedPendulum (returns up to 250) and on HalfCheetah.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pandas as pd

from vebench.report import stats
from vebench.report.data import ROW_LABEL, h0_sources, target_variance_frame

SCORES = {"final": "final return", "auc": "mean return over training"}
TARGET_SCORE = "target statistics"  # claim 7's cells: no return score
MARGIN = 0.1
ALPHA = 0.025  # per direction: a 95% two-sided interval on one side of the threshold
MIN_SEEDS = 3  # the smallest n at which the interval covered >= 90% in every simulated world
PAPER_PEAK_H = 5  # "close to all variants of SAC reach their peak performance for H = 5"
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
GRADIENT_FLAT = float(np.log(2.0))  # "flat": the critic's spread changes by less than 2x
PAPER_SPEEDUP = 15.0  # "up to 15x faster in wall-clock time" at H = 5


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


# ----- building the comparisons ---------------------------------------------------------------
def _scores(runs: pd.DataFrame, score: str) -> dict[tuple, pd.Series]:
    """config tuple -> the scores of its runs, indexed by seed (NaN scores are dropped by the
    statistics)."""
    return {key: g.set_index("seed")[score].astype(float) for key, g in runs.groupby(CONFIG)}


def seed_matrix(samples: dict, keys: Sequence[tuple]) -> np.ndarray:
    """[S, K]: column k the scores of configuration keys[k], row s those of the s-th seed (in
    seed order) of the S seeds every configuration has a finite score for. samples: config key
    -> scores indexed by seed (a plain array: its i-th value is seed i's)."""
    columns = [pd.Series(samples[k], dtype=float).rename(i) for i, k in enumerate(keys)]
    return stats.common_seeds(pd.concat(columns, axis=1, join="inner").sort_index().to_numpy())


def _finite(values) -> np.ndarray:
    v = np.asarray(values, float)
    return v[np.isfinite(v)]


def _diverged(runs: pd.DataFrame) -> dict[tuple, int]:
    return {key: int((g.status == "diverged").sum()) for key, g in runs.groupby(CONFIG)}


def _scale(runs: pd.DataFrame, score: str) -> dict[str, float]:
    iqms = runs.groupby(CONFIG)[score].apply(
        lambda s: float(stats.iqm(s.dropna())) if s.notna().any() else 0.0
    )
    return {
        setting: max(float(np.abs(v).max()), 1e-8) for setting, v in iqms.groupby(level="setting")
    }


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


def _curves(scores: dict[tuple, pd.Series], agent: str, expansions: tuple[str, ...]):
    """Horizon curves: (setting, agent, expansion, model, particles) -> {H: config key}, the
    H = 0 point from `data.h0_sources`."""
    curves: dict[tuple, dict[int, tuple]] = {}
    for key in scores:
        setting, ag, exp, model, p, h = key
        if ag == agent and exp in expansions and h > 0:
            curves.setdefault((setting, ag, exp, model, p), {})[h] = key
    for (setting, ag, exp, model, p), curve in curves.items():
        for e, m in h0_sources(exp, model):
            if (setting, ag, e, m, p, 0) in scores:
                curve[0] = (setting, ag, e, m, p, 0)
                break
    return {k: dict(sorted(v.items())) for k, v in curves.items()}


def _name(setting, agent, exp, model, p, h=None) -> str:
    label = f"{setting}: {agent.upper()} {ROW_LABEL[(exp, model)]}" + (f" P={p}" if p > 1 else "")
    return label + (f" H={h}" if h is not None else "")


def shrinking_gain_weights(horizons: Sequence[int]) -> list[float]:
    """Weights on IQM(H_0..H_K) of: the first step's gain per unit H minus the mean per-unit-H
    gain of the later steps, g_0 - mean(g_1..g_{K-1}) with g_i = (S(H_{i+1}) - S(H_i)) /
    (H_{i+1} - H_i). Positive: the gain of each additional step is smaller (the paper's
    'diminishing return'). Needs K >= 2 (three horizons)."""
    k = len(horizons) - 1
    w = np.zeros(k + 1)
    for i in range(k):
        step = 1.0 / (horizons[i + 1] - horizons[i])
        factor = 1.0 if i == 0 else -1.0 / (k - 1)
        w[i + 1] += factor * step
        w[i] -= factor * step
    return w.tolist()


def diminishing(scores, scale, agent: str, claim: int) -> list[Comparison]:
    """Per CE / Retrace horizon curve with H = 0 and at least two H > 0: the shrinking-gain
    contrast (`shrinking_gain_weights`) over all its horizons, > 0."""
    out = []
    for key, curve in _curves(scores, agent, ("critic", "retrace")).items():
        hs = list(curve)
        if 0 not in curve or len(hs) < 3:
            continue
        weights = shrinking_gain_weights(hs)
        terms = tuple((curve[h], w) for h, w in zip(hs, weights, strict=True))
        out.append(
            Comparison(
                claim,
                _name(*key),
                f"gain/step of H 0->{hs[1]} minus the mean "
                f"gain/step after it (H = {','.join(map(str, hs))})",
                terms,
                "above",
                0.0,
                scale[key[0]],
            )
        )
    return out


def degradation(scores, scale, agent: str, claim: int, models) -> list[Comparison]:
    """Per AE curve with two H > 0: S(Hmax) - S(Hmin) < 0 (Hmin: the shortest H > 0)."""
    out = []
    for key, curve in _curves(scores, agent, ("actor",)).items():
        hs = [h for h in curve if h > 0]
        if len(hs) < 2 or key[3] not in models:
            continue
        terms = ((curve[hs[-1]], 1.0), (curve[hs[0]], -1.0))
        out.append(
            Comparison(
                claim,
                _name(*key),
                f"S(H={hs[-1]}) - S(H={hs[0]})",
                terms,
                "below",
                0.0,
                scale[key[0]],
            )
        )
    return out


def paired(scores, scale, claim: int, pairs, statistic: str, kind: str) -> list[Comparison]:
    """For each (a_key, b_key, where) present: S(a) - S(b) against MARGIN x the scale."""
    out = []
    for a_key, b_key, where in pairs:
        if a_key in scores and b_key in scores:
            m = MARGIN * scale[a_key[0]]
            out.append(
                Comparison(
                    claim,
                    where,
                    f"{statistic} (margin {m:.3g})",
                    ((a_key, 1.0), (b_key, -1.0)),
                    kind,
                    m,
                    scale[a_key[0]],
                )
            )
    return out


def particle_pairs(scores) -> list[tuple[tuple, tuple, str]]:
    """(P > 1 config, its P = 1 counterpart, label) for claim 6: the same method and H with one
    particle; at H = 0, where the suites share one plain run between methods, the method's own
    H = 0 run or else the plain agent's (`data.h0_sources`), as the curves take their H = 0."""
    pairs = []
    for key in scores:
        setting, agent, exp, model, p, h = key
        if p == 1:
            continue
        candidates = [(setting, agent, exp, model, 1, h)]
        if h == 0:
            candidates += [(setting, agent, e, m, 1, 0) for e, m in h0_sources(exp, model)]
        base = next((c for c in candidates if c in scores), None)
        if base is not None:
            method = f" {ROW_LABEL[(exp, model)]}" if exp != "none" else ""
            pairs.append((key, base, f"{setting}: {agent.upper()}{method} P={p} H={h} vs P=1"))
    return pairs


def comparisons(scores, scale) -> list[Comparison]:
    """Every comparison behind claims 1-6 for one score."""
    oracle = [
        (k, (*k[:3], "learned", *k[4:]), _name(*k[:2], k[2], "oracle", *k[4:]))
        for k in scores
        if k[3] == "oracle" and k[5] > 0
    ]
    retrace = [
        (
            k,
            (k[0], k[1], "retrace", "none", k[4], k[5]),
            f"{k[0]}: {k[1].upper()} CE {k[3]} vs Retrace H={k[5]}",
        )
        for k in scores
        if k[2] == "critic" and k[4] == 1 and k[5] > 0
    ]
    particles = particle_pairs(scores)
    return (
        diminishing(scores, scale, "sac", 1)
        + paired(scores, scale, 2, oracle, "S(oracle) - S(learned)", "below")
        + paired(scores, scale, 3, retrace, "S(CE) - S(Retrace)", "below")
        + degradation(scores, scale, "sac", 4, ("oracle",))
        + diminishing(scores, scale, "ddpg", 5)
        + degradation(scores, scale, "ddpg", 5, ("oracle", "learned"))
        + paired(scores, scale, 6, particles, "S(P>1) - S(P=1)", "within")
    )


# ----- evaluating them ----------------------------------------------------------------------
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


def peak_note(c: Comparison, scores, resamples: int = 2000) -> str:
    """Claim 1's companion: the H of the highest IQM, and the central 95% of its bootstrap
    distribution (the common seeds resampled, each drawn seed with its runs at every H),
    beside the paper's H = 5."""
    keys = [k for k, _ in c.terms]
    hs = [k[5] for k in keys]
    rng = np.random.default_rng(stats.SEED)
    values = seed_matrix(scores, keys)  # [S, K]
    n = len(values)
    if n < 2:
        return ""
    draws = stats.iqm(values[rng.integers(0, n, (resamples, n))], axis=1)  # [resamples, K]
    peaks = np.asarray(hs)[np.argmax(draws, axis=-1)]
    best = hs[int(np.argmax(stats.iqm(values, axis=0)))]
    lo, hi = np.quantile(peaks, [0.025, 0.975], method="nearest")
    return f"peak at H = {best} (bootstrap 95%: H {lo}-{hi}; paper: H = {PAPER_PEAK_H})"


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


def holm_counts(cells: list[Cell]) -> tuple[int, int]:
    """Cells that support / contradict the claim on their own after Holm's correction."""
    usable = [c for c in cells if c.estimate.n >= MIN_SEEDS]
    support = stats.holm([c.p_support for c in usable], ALPHA)
    contradict = stats.holm([c.p_contradict for c in usable], ALPHA)
    return sum(support), sum(contradict)


# ----- claims 7-10: per-run diagnostics -------------------------------------------------------
def per_run_log_spread(frame: pd.DataFrame, runs: pd.DataFrame) -> tuple[dict, dict]:
    """Per config key: each run's log of its mean over training of a gradient spread (indexed
    by seed), and how many of its runs' spread vanished. frame: a metric's rows (run_id, value;
    one per interval, each a mean over the interval's updates); runs: `data.per_run` rows.

    A spread of exactly 0 is a measurement, not a gap: every update of that interval had a
    zero gradient (a saturated actor's). It enters the run's mean. A run whose spread is 0 in
    every interval has no log: it takes the smallest per-run value of its agent on its setting
    (`CONFIG[:2]`). Its true value lies below every one measured, so the rule understates the
    vanishing (conservative), and the cell's note counts such runs."""
    ok = frame[np.isfinite(frame.value)]
    with np.errstate(divide="ignore"):
        log_mean = np.log(ok.groupby("run_id").value.mean()).rename("v")
    joined = runs.set_index("run_id").join(log_mean, how="inner").reset_index()
    joined["vanished"] = joined.v == -np.inf
    smallest = (
        joined.v.where(~joined.vanished).groupby([joined[c] for c in CONFIG[:2]]).transform("min")
    )
    joined["v"] = joined.v.where(~joined.vanished, smallest)
    groups = joined.dropna(subset=["v"]).groupby(CONFIG)
    return (
        {key: g.set_index("seed").v.astype(float) for key, g in groups},
        {key: int(g.vanished.sum()) for key, g in groups},
    )


def _diagnostic_cell(c: Comparison, samples: dict, score: str, part: str, note: str = "") -> Cell:
    cell = evaluate(c, samples, {}, score)
    return dataclasses.replace(cell, part=part, note=note)


def _vanished_note(keys, vanished: dict, part: str) -> str:
    k = sum(vanished.get(key, 0) for key in keys)
    if not k:
        return ""
    return (
        f"{k} run(s) whose {part} gradient vanished (spread 0) in every interval take the "
        "smallest per-run value of their agent on this setting"
    )


def gradient_cells(runs: pd.DataFrame, metrics: pd.DataFrame) -> list[Cell]:
    """Per AE curve with two H > 0, the log of each run's mean over training of its gradient
    std (`per_run_log_spread`): the actor's at Hmax minus at Hmin above 0 (it grows), the
    critic's within +-log 2 (flat)."""
    cells = []
    for metric, part, kind, threshold in (
        ("actor_grad_std", "actor", "above", 0.0),
        ("critic_grad_std", "critic", "within", GRADIENT_FLAT),
    ):
        per_run, vanished = per_run_log_spread(metrics[metrics.metric == metric], runs)
        for agent in ("sac", "ddpg"):
            for key, curve in _curves(per_run, agent, ("actor",)).items():
                hs = [h for h in curve if h > 0]
                if len(hs) < 2:
                    continue
                terms = ((curve[hs[-1]], 1.0), (curve[hs[0]], -1.0))
                c = Comparison(
                    8,
                    _name(*key) + f" ({part})",
                    f"log mean {metric}: H={hs[-1]} minus H={hs[0]}",
                    terms,
                    kind,
                    threshold,
                    1.0,
                )
                note = _vanished_note([k for k, _ in terms], vanished, part)
                cells.append(_diagnostic_cell(c, per_run, DIAGNOSTIC_CLAIMS[8], part, note))
    return cells


def target_cells(tv: pd.DataFrame) -> list[Cell]:
    """From the target-variance suite (`data.target_variance_frame`), per setting, with the run
    (seed) as the unit (checkpoints of one run are not independent): each
    run's mean over its checkpoints of log(var(Hmax) / var(Hmin)) (claim 7, above 0), of the
    symmetric relative change of the target mean |m(Hmax) - m(Hmin)| / max(|m(Hmin)|,
    |m(Hmax)|) (claim 7, below MARGIN; bounded by 2 and stable near zero), and of
    log(W(Hmax) / W(Hmin)) (claim 9, below 0)."""
    cells = []
    for setting, g in tv.groupby("setting"):
        hs = sorted(g.h.unique())
        if len(hs) < 2:
            continue
        wide = g.pivot_table(index=["run_id", "env_step"], columns=["kind", "h"], values="value")
        seed_of = g.groupby("run_id").seed.first()
        lo, hi = hs[0], hs[-1]
        tiny = 1e-12
        mean_lo, mean_hi = wide[("target_mean", lo)], wide[("target_mean", hi)]
        values = {
            "variance": np.log(
                np.maximum(wide[("target_var", hi)], tiny)
                / np.maximum(wide[("target_var", lo)], tiny)
            ),
            "mean": np.abs(mean_hi - mean_lo)
            / np.maximum(np.maximum(np.abs(mean_lo), np.abs(mean_hi)), 1e-8),
            "wasserstein": np.log(
                np.maximum(wide[("wasserstein", hi)], tiny)
                / np.maximum(wide[("wasserstein", lo)], tiny)
            ),
        }
        specs = {
            "variance": (7, "above", 0.0, f"mean log(var H={hi} / var H={lo}), per run"),
            "mean": (
                7,
                "below",
                MARGIN,
                f"relative change of the target mean H={lo} -> H={hi}, per run (margin {MARGIN})",
            ),
            "wasserstein": (9, "below", 0.0, f"mean log(W H={hi} / W H={lo}), per run"),
        }
        for part, v in values.items():
            claim, kind, threshold, text = specs[part]
            key = (setting, part)
            per_run = v.groupby(level="run_id").mean()
            samples = {key: per_run.rename(index=seed_of).astype(float)}
            c = Comparison(
                claim, f"{setting}: target {part}", text, ((key, 1.0),), kind, threshold, 1.0
            )
            cells.append(_diagnostic_cell(c, samples, TARGET_SCORE, part if claim == 7 else ""))
    return cells


def timing_cells(runs: pd.DataFrame, timings: pd.DataFrame | None = None) -> list[Cell]:
    """Per setting and device with CE (oracle or learned) and Retrace at H = 5: the ratio of
    their training times of one program. From the controlled timings (`vebench time`, whose
    cells of one measurement saw one host load; those of the newest estimator) where a setting
    and device has them, else from the median full-run walls (wall minus compile), whose loads
    may differ; per CE model (the note says which).
    A timing is one measurement per program, not a distribution over seeds: no interval;
    supported when Retrace is faster (ratio > 1), beside the paper's 'up to 15x'."""
    from vebench.report import timetable

    walls = timetable.measured(runs) if not runs.empty else pd.DataFrame()
    has_timings = timings is not None and not timings.empty
    timed = timetable.timed_by_measurement(timings) if has_timings else pd.DataFrame()
    if not timed.empty:  # a setting's measurements of its newest estimator (`timing.ESTIMATOR`)
        newest = timed.groupby(["setting", "agent", "device"]).estimator.transform("max")
        timed = timed[timed.estimator == newest]
    # (setting, agent, device, CE model) -> (basis, [(CE / Retrace, programs), ...])
    chosen: dict[tuple, tuple[str, list[tuple[float, int]]]] = {}
    for table, basis in ((timed, "timed"), (walls, "walls")):
        if table.empty:
            continue
        at5 = table[(table.horizon == 5) & (table.particles == 1)]
        # A timed ratio is taken within one measurement (one host load), then the median over
        # the measurements; the walls' cells are medians over programs already.
        # Times of programs of different seed counts are not compared (`timetable.measured`).
        by = ["setting", "agent", "device", "seeds_per_program"]
        by += ["measurement"] if basis == "timed" else []
        found = {}
        for key, g in at5.groupby(by):
            retrace = g[g.expansion == "retrace"]
            for _, ce in g[g.expansion == "critic"].iterrows():
                if retrace.empty:
                    continue
                where = (*key[:3], ce.model)
                ratio = float(ce.seconds / retrace.seconds.iloc[0])
                found.setdefault(where, []).append(
                    (ratio, int(min(ce.programs, retrace.programs.iloc[0])))
                )
        for where, values in found.items():
            chosen.setdefault(where, (basis, values))  # timed before walls
    return [_timing_cell(*where, values, basis) for where, (basis, values) in chosen.items()]


def _timing_cell(setting, agent, device, model, values, basis: str) -> Cell:
    """values: (ratio, programs) per measurement (timed) or the one walls' cell."""
    ratio = float(np.median([r for r, _ in values]))
    n = len(values) if basis == "timed" else values[0][1]
    basis = "timed by `vebench time`" if basis == "timed" else "full-run walls"
    est = stats.Estimate(ratio, float("nan"), float("nan"), n)
    return Cell(
        10,
        f"{setting}: {agent.upper()} CE {model} vs Retrace H=5 on {device}",
        "time(CE) / time(Retrace)",
        est,
        "supported" if ratio > 1 else "contradicted",
        DIAGNOSTIC_CLAIMS[10],
        note=f"{ratio:.1f}x, {basis} (paper: up to {PAPER_SPEEDUP:.0f}x)",
    )


def all_cells(
    runs: pd.DataFrame, metrics: pd.DataFrame, timings: pd.DataFrame | None = None
) -> list[Cell]:
    """Every cell of every claim, claims 1-6 for each score. runs: `data.per_run` rows;
    metrics: tidy metric rows; timings: `vebench time` rows (`data.Results.timings`), which
    claim 10 prefers to full-run walls."""
    cells: list[Cell] = []
    if not runs.empty:
        diverged = _diverged(runs)
        for score, name in SCORES.items():
            scores, scale = _scores(runs, score), _scale(runs, score)
            spread = pooled_sd(scores)
            for c in comparisons(scores, scale):
                cell = evaluate(c, scores, diverged, name, spread)
                if c.claim in (1, 5) and c.kind == "above":
                    notes = (peak_note(c, scores), cell.note)
                    cell = dataclasses.replace(cell, note="; ".join(n for n in notes if n))
                cells.append(cell)
        cells += target_cells(target_variance_frame(metrics, runs))
        cells += gradient_cells(runs, metrics)
        cells += timing_cells(runs, timings)
    return cells


def _pools_by_part(cells: list[Cell]) -> dict[str, Cell | None]:
    """part -> the pooled cell of that half's cells with enough seeds (`pooled`; None without
    one); one part ('') for a claim of one test."""
    usable = [c for c in cells if c.estimate.n >= MIN_SEEDS]
    parts = sorted({c.part for c in cells})
    return {part: pooled([c for c in usable if c.part == part]) for part in parts}


def claim_pools(cells: list[Cell]) -> list[Cell]:
    """The pooled cells of a claim's tests: one, or one per half for a claim of two halves
    (7, 8); none for timings or without cells of enough seeds."""
    return [p for p in _pools_by_part(cells).values() if p is not None]


def seeds_needed(cells: list[Cell]) -> str:
    """The seeds per configuration at which every pooled test of the claim would decide with
    80% power at the observed effects and spreads (the largest over its halves), as text: a
    number, 'more than 100' (`stats.MAX_PLANNED_SEEDS`; also where an estimate sits on its
    threshold), or '' where the claim has no pooled test (timings, too few seeds)."""
    pools = claim_pools(cells)
    if not pools:
        return ""
    return _planned_text([planned_seeds(p) for p in pools])


def _planned_text(needs: list[int | None]) -> str:
    if any(n is None for n in needs):
        return f"more than {stats.MAX_PLANNED_SEEDS}"
    return str(max(needs))


def _is_timing(cell: Cell) -> bool:
    """Claim 10's cells: one measurement per program, no comparison of seeds, no interval."""
    return cell.comparison is None and not cell.estimate.has_interval


def claim_verdict(cells: list[Cell]) -> tuple[str, Cell | None]:
    """The claim's verdict and the pooled cell behind it. A claim of two halves (7, 8) pools
    each half on its own and needs both: supported when both are, contradicted when either is.
    Claim 10 (timings, no intervals): supported when Retrace is faster in every timed cell,
    contradicted when in none, else mixed."""
    if not cells:
        return "not enough data", None
    if all(_is_timing(c) for c in cells):
        # Timings (claim 10): one measurement per program, no interval to pool.
        supported = sum(c.verdict == "supported" for c in cells)
        return (
            "supported"
            if supported == len(cells)
            else "contradicted"
            if supported == 0
            else "mixed"
        ), None
    usable = [c for c in cells if c.estimate.n >= MIN_SEEDS]
    if not usable:
        return f"too few seeds (n = {max(c.estimate.n for c in cells)})", None
    pools = _pools_by_part(cells)
    parts = list(pools)
    if len(parts) == 1:
        pool = pools[parts[0]]
        return (pool.verdict if pool else "inconclusive"), pool
    verdicts = [p.verdict if p else "inconclusive" for p in pools.values()]
    if "contradicted" in verdicts:
        return "contradicted", None
    if all(v == "supported" for v in verdicts):
        return "supported", None
    return "inconclusive", None


def table(cells: list[Cell]) -> pd.DataFrame:
    """One row per claim and score: claim, statement, score, verdict (the pooled test), n
    (the fewest seeds the configurations of one of its cells have in common), cells (how many
    support / contradict on their own, Holm, of the cells with enough seeds; and how many were
    left out for fewer than `MIN_SEEDS`, a configuration not yet run on all its seeds),
    diverged (runs lost to divergence in those cells), seeds_for_power (the seeds per
    configuration its pooled test would need to decide with 80% power, were the observed
    effect and spreads true: `seeds_needed`), evidence (the pooled estimate) and reason (one
    line)."""
    rows = []
    for number, text in CLAIMS.items():
        scores = (
            [DIAGNOSTIC_CLAIMS[number]] if number in DIAGNOSTIC_CLAIMS else list(SCORES.values())
        )
        for score in scores:
            mine = [c for c in cells if c.claim == number and c.score == score]
            verdict, pool = claim_verdict(mine)
            support, contradict = holm_counts(mine)
            decided = [c for c in mine if c.estimate.n >= MIN_SEEDS or _is_timing(c)]
            short = len(mine) - len(decided)
            # With no cell of enough seeds the verdict says "too few seeds"; n is theirs then.
            used = decided or mine
            left_out = (
                f"; {short} with fewer than {MIN_SEEDS} seeds left out" if short and decided else ""
            )
            n = min((c.estimate.n for c in used), default=0)
            if pool is not None:
                evidence = f"{pool.where}: {pool.statistic} = {pool.estimate.text(3)}"
            elif number == 10 and mine:
                evidence = "; ".join(f"{c.where}: {c.note}" for c in mine[:3])
            elif mine:
                evidence = "; ".join(f"{c.where}: {c.estimate.text(3)}" for c in mine[:2])
            else:
                evidence = "the results hold no comparison this claim needs"
            notes = [c.note for c in mine if c.note]
            planned = seeds_needed(mine)
            rows.append(
                {
                    "claim": number,
                    "statement": text,
                    "score": score,
                    "verdict": verdict,
                    "n": n,
                    "cells": f"{support} support, {contradict} contradict on their own (Holm) of "
                    f"{len(used)}{left_out}"
                    if mine
                    else "0",
                    "diverged": sum(c.diverged for c in used),
                    "seeds_for_power": planned,
                    "evidence": evidence,
                    "reason": reason(verdict, pool, mine) + (f"; {notes[0]}" if notes else ""),
                }
            )
    return pd.DataFrame(rows)


def reason(verdict: str, pool: Cell | None, cells: list[Cell]) -> str:
    """One line saying why."""
    if not cells:
        return "no configuration pair this claim compares was run"
    if verdict.startswith("too few seeds"):
        return f"fewer than {MIN_SEEDS} seeds in the configurations compared"
    pools = _pools_by_part(cells)
    if pool is None and len(pools) > 1:
        halves = "; ".join(
            f"the {part} half {half.verdict}, pooled {half.estimate.text(3)} (claim's side: "
            f"{half.comparison.kind} {half.comparison.threshold:.3g})"
            if half is not None
            else f"the {part} half without a cell of {MIN_SEEDS} seeds"
            for part, half in pools.items()
        )
        return f"{halves} (the claim needs both)"
    if pool is None:
        return f"{sum(c.verdict == 'supported' for c in cells)} of {len(cells)} cells support"
    side = {
        "supported": "on the claim's side of",
        "contradicted": "on the other side of",
        "inconclusive": "across",
    }.get(verdict, "across")
    return f"the pooled 95% interval {pool.estimate.text(3)} lies {side} the threshold"


def cells_table(cells: list[Cell]) -> pd.DataFrame:
    """Every cell: claim, score, where, statistic, estimate, CI, seeds, p-values, diverged
    runs, verdict, the seeds per configuration for 80% power (`planned_seeds`), note."""
    columns = [
        "claim",
        "score",
        "where",
        "statistic",
        "estimate",
        "ci_low",
        "ci_high",
        "min_seeds",
        "p_support",
        "p_contradict",
        "diverged",
        "verdict",
        "seeds_for_power",
        "note",
    ]
    return pd.DataFrame(
        [
            {
                "claim": c.claim,
                "score": c.score,
                "where": c.where,
                "statistic": c.statistic,
                "estimate": c.estimate.value,
                "ci_low": c.estimate.lo,
                "ci_high": c.estimate.hi,
                "min_seeds": c.estimate.n,
                "p_support": c.p_support,
                "p_contradict": c.p_contradict,
                "diverged": c.diverged,
                "verdict": c.verdict,
                "seeds_for_power": _planned_text([planned_seeds(c)])
                if c.comparison is not None and c.estimate.n >= MIN_SEEDS
                else "",
                "note": c.note,
            }
            for c in cells
        ],
        columns=columns,
    )

"""The comparisons behind claims 1-6, on the runs' returns: which configurations each cell
contrasts, with which weights, against which threshold (`comparisons`), for each score
(`return_cells`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pandas as pd

from vebench.report import stats
from vebench.report.claims.cells import (
    CONFIG,
    MARGIN,
    MIN_SEEDS,
    SCORES,
    Cell,
    Comparison,
    evaluate,
    pooled_sd,
    seed_matrix,
)
from vebench.report.data import ROW_LABEL, h0_sources

PAPER_PEAK_H = 5  # "close to all variants of SAC reach their peak performance for H = 5"
# The paper's "longer horizons", at which AE degrades (claims 4, 5) and its actor gradient's
# spread explodes (claim 8), are the long end of its grid H = 0, 1, 3, 5, 10, 20, 30; "for
# shorter horizons, the performance is comparable". A curve not yet run that far (H = 1, 3 of
# a study in progress) does not test those claims.
LONG_H = 10


def scores_by_config(runs: pd.DataFrame, score: str) -> dict[tuple, pd.Series]:
    """config tuple -> the scores of its runs, indexed by seed (NaN scores are dropped by the
    statistics)."""
    return {key: g.set_index("seed")[score].astype(float) for key, g in runs.groupby(CONFIG)}


def diverged_runs(runs: pd.DataFrame) -> dict[tuple, int]:
    return {key: int((g.status == "diverged").sum()) for key, g in runs.groupby(CONFIG)}


def return_scale(runs: pd.DataFrame, score: str) -> dict[str, float]:
    iqms = runs.groupby(CONFIG)[score].apply(
        lambda s: float(stats.iqm(s.dropna())) if s.notna().any() else 0.0
    )
    return {
        setting: max(float(np.abs(v).max()), 1e-8) for setting, v in iqms.groupby(level="setting")
    }


def horizon_curves(scores: dict[tuple, pd.Series], agent: str, expansions: tuple[str, ...]):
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


def config_label(setting, agent, exp, model, p, h=None) -> str:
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


def settled_curve(curve: dict[int, tuple], scores, testable) -> tuple[dict[int, tuple], str]:
    """A horizon curve (`horizon_curves`) without its points still waiting for seeds, and a
    note naming them; the whole curve and no note where what is settled is not `testable` (a
    predicate on a curve), so that its cell stays, "too few seeds", and is counted as left out
    rather than vanish. A point waits when it has fewer recorded runs than min(`MIN_SEEDS`,
    the curve's most): a study run a seed at a time has one seed at its newest H for hours,
    and with that point in, the curve's common seeds would be 1 and the whole curve would
    leave its claim. Diverged runs are recorded runs: they count, so a horizon is never left
    out for diverging."""
    counts = {h: len(scores[key]) for h, key in curve.items()}
    most = max(counts.values())
    need = min(MIN_SEEDS, most)
    kept = {h: key for h, key in curve.items() if counts[h] >= need}
    if not testable(kept):
        return curve, ""
    waiting = [f"H={h} waits ({n} of {most} seeds)" for h, n in counts.items() if n < need]
    return kept, "; ".join(waiting)


def _shrinking_testable(curve: dict[int, tuple]) -> bool:
    """Claim 1's contrast needs H = 0 and two H > 0."""
    return 0 in curve and len(curve) >= 3


def diminishing(scores, scale, agent: str, claim: int) -> list[Comparison]:
    """Per CE / Retrace horizon curve with H = 0 and at least two H > 0 settled
    (`settled_curve`): the shrinking-gain contrast (`shrinking_gain_weights`) over all its
    settled horizons, > 0."""
    out = []
    for key, full in horizon_curves(scores, agent, ("critic", "retrace")).items():
        curve, waiting = settled_curve(full, scores, _shrinking_testable)
        if not _shrinking_testable(curve):
            continue
        hs = list(curve)
        weights = shrinking_gain_weights(hs)
        terms = tuple((curve[h], w) for h, w in zip(hs, weights, strict=True))
        out.append(
            Comparison(
                claim,
                config_label(*key),
                with_waiting(
                    f"gain/step of H 0->{hs[1]} minus the mean "
                    f"gain/step after it (H = {','.join(map(str, hs))})",
                    waiting,
                ),
                terms,
                "above",
                0.0,
                scale[key[0]],
            )
        )
    return out


def _long_curve_horizons(curve: dict[int, tuple]) -> list[int] | None:
    """The H > 0 of a horizon curve (`horizon_curves`), shortest first, where it has two and
    reaches `LONG_H`; else None."""
    hs = [h for h in curve if h > 0]
    return hs if len(hs) >= 2 and hs[-1] >= LONG_H else None


def _reaches_long_h(curve: dict[int, tuple]) -> bool:
    return _long_curve_horizons(curve) is not None


def longest_against_shortest(full: dict[int, tuple], scores):
    """The contrast of the long-horizon claims (4, 5, 8) on a horizon curve (`horizon_curves`):
    ((Hmax, Hmin), terms S(Hmax) - S(Hmin), waiting), over its settled points (`settled_curve`)
    where those have two H > 0 and reach `LONG_H`; else None. waiting: `settled_curve`'s note,
    to go after the statistic (`with_waiting`)."""
    curve, waiting = settled_curve(full, scores, _reaches_long_h)
    hs = _long_curve_horizons(curve)
    if hs is None:
        return None
    return (hs[-1], hs[0]), ((curve[hs[-1]], 1.0), (curve[hs[0]], -1.0)), waiting


def with_waiting(statistic: str, waiting: str) -> str:
    """A cell's statistic followed by the horizons its curve left out for waiting for seeds."""
    return statistic + (f"; {waiting}" if waiting else "")


def degradation(scores, scale, agent: str, claim: int, models) -> list[Comparison]:
    """Per AE curve with two H > 0 reaching `LONG_H`: S(Hmax) - S(Hmin) < 0 (Hmin: the shortest
    H > 0), over its settled points (`longest_against_shortest`)."""
    out = []
    for key, full in horizon_curves(scores, agent, ("actor",)).items():
        if key[3] not in models:
            continue
        contrast = longest_against_shortest(full, scores)
        if contrast is None:
            continue
        (hi, lo), terms, waiting = contrast
        out.append(
            Comparison(
                claim,
                config_label(*key),
                with_waiting(f"S(H={hi}) - S(H={lo})", waiting),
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
        (k, (*k[:3], "learned", *k[4:]), config_label(*k[:2], k[2], "oracle", *k[4:]))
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


def return_cells(runs: pd.DataFrame) -> list[Cell]:
    """The cells of claims 1-6, for each score in `SCORES`. runs: `data.per_run` rows."""
    cells: list[Cell] = []
    diverged = diverged_runs(runs)
    for score, name in SCORES.items():
        scores, scale = scores_by_config(runs, score), return_scale(runs, score)
        spread = pooled_sd(scores)
        for c in comparisons(scores, scale):
            cell = evaluate(c, scores, diverged, name, spread)
            if c.claim in (1, 5) and c.kind == "above":
                notes = (peak_note(c, scores), cell.note)
                cell = dataclasses.replace(cell, note="; ".join(n for n in notes if n))
            cells.append(cell)
    return cells

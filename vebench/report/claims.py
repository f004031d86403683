"""The paper's seven conclusions, each tested on the results.

Every claim is tested in *cells* (an environment setting and a method), each cell gives a
statistic with a 95% bootstrap interval over seeds and a verdict, and a claim's verdict sums up
its cells. Claims 1-6 are tested twice, on two scores of a run (`SCORES`): its final evaluation
return, and its mean return over training (the area under its learning curve, which is where
faster learning shows when every method ends near the maximum). Comparisons that ask
"on par" or "marginal" use a margin of `MARGIN` times the setting's return scale (the largest
|IQM| of any configuration in that setting), so that they mean the same on InvertedPendulum
(returns up to 1000) and on HalfCheetah.

Cell verdicts: 'supported' / 'contradicted' when the interval lies on one side of the claim's
threshold, 'inconclusive' when it straddles it, and cells without two seeds in every
configuration they need are not cells. A claim is 'supported' when more than half its cells
support it and none contradicts it (so claim 7, two cells, needs both), 'contradicted' when more
than half contradict it and none supports it, 'mixed' when some cells do each, otherwise
'inconclusive'; 'not enough data' when it has no cell.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from vebench.report import stats
from vebench.report.data import ROW_LABEL, h0_sources, target_variance_frame

SCORES = {"final": "final return", "auc": "mean return over training"}
TARGET_SCORE = "target statistics"   # claim 7's cells: no return score
MARGIN = 0.1
CONFIG = ["setting", "agent", "expansion", "model", "particles", "horizon"]

CLAIMS = {
    1: "Return gains shrink with each additional step of the horizon H (CE, Retrace)",
    2: "The oracle model is only marginally better than the learned model at equal H",
    3: "Model-free Retrace is on par with model-based critic expansion",
    4: "Actor expansion degrades at long horizons, even with the oracle",
    5: "DDPG shows the same pattern, so target variance is not the cause",
    6: "More particles do not change the picture",
    7: "Target variance grows with H while the target mean barely moves",
}


@dataclasses.dataclass(frozen=True)
class Cell:
    claim: int
    where: str
    statistic: str
    estimate: stats.Estimate
    verdict: str
    score: str = TARGET_SCORE   # a name in SCORES' values, for claims 1-6


def _scores(runs: pd.DataFrame, score: str) -> dict[tuple, np.ndarray]:
    """config tuple -> the scores of its runs (NaN scores dropped later)."""
    return {key: g[score].to_numpy(float) for key, g in runs.groupby(CONFIG)}


def _scale(runs: pd.DataFrame, score: str) -> dict[str, float]:
    iqms = runs.groupby(CONFIG)[score].apply(lambda s: float(stats.iqm(s.dropna())) if
                                             s.notna().any() else 0.0)
    return {setting: max(float(np.abs(v).max()), 1e-8)
            for setting, v in iqms.groupby(level="setting")}


def _enough(*samples: np.ndarray) -> bool:
    return all(np.isfinite(s).sum() >= 2 for s in samples)


def _verdict(est: stats.Estimate, support, contradict) -> str:
    if support(est):
        return "supported"
    if contradict(est):
        return "contradicted"
    return "inconclusive"


def _curves(scores: dict[tuple, np.ndarray], agent: str, expansions: tuple[str, ...]):
    """Horizon curves: (setting, agent, expansion, model, particles) -> {H: scores}, the H = 0
    point from `data.h0_sources`."""
    curves: dict[tuple, dict[int, np.ndarray]] = {}
    for (setting, ag, exp, model, p, h), s in scores.items():
        if ag == agent and exp in expansions and h > 0:
            curves.setdefault((setting, ag, exp, model, p), {})[h] = s
    for (setting, ag, exp, model, p), curve in curves.items():
        for e, m in h0_sources(exp, model):
            if (setting, ag, e, m, p, 0) in scores:
                curve[0] = scores[(setting, ag, e, m, p, 0)]
                break
    return {k: dict(sorted(v.items())) for k, v in curves.items()}


def _name(setting, agent, exp, model, p, h=None) -> str:
    label = f"{setting}: {agent.upper()} {ROW_LABEL[(exp, model)]}" + (f" P={p}" if p > 1 else "")
    return label + (f" H={h}" if h is not None else "")


def diminishing_cells(scores, agent: str, claim: int) -> list[Cell]:
    """Per horizon curve with H = 0 and two positive H: the gain per step of the first step(s),
    (S(H1) - S(0)) / H1, minus the gain per step after it, (S(Hmax) - S(H1)) / (Hmax - H1).
    Positive: gains shrink. Supported when the interval is above 0."""
    cells = []
    for key, curve in _curves(scores, agent, ("critic", "retrace")).items():
        hs = [h for h in curve if h > 0]
        if 0 not in curve or len(hs) < 2 or not _enough(curve[0], curve[hs[0]], curve[hs[-1]]):
            continue
        h1, hm = hs[0], hs[-1]

        def gain_shrinkage(s0, s1, sm, h1=h1, hm=hm):
            return (stats.iqm(s1) - stats.iqm(s0)) / h1 - (stats.iqm(sm) - stats.iqm(s1)) / (hm - h1)

        est = stats.bootstrap([curve[0], curve[h1], curve[hm]], gain_shrinkage)
        cells.append(Cell(claim, _name(*key), f"gain/step H 0->{h1} minus H {h1}->{hm}", est,
                          _verdict(est, lambda e: e.lo > 0, lambda e: e.hi < 0)))
    return cells


def degradation_cells(scores, agent: str, claim: int) -> list[Cell]:
    """Per AE curve with two positive H: S(Hmax) - S(Hmin), Hmin the shortest H > 0 (AE's best
    in the paper). Supported (degrades) when the interval is below 0."""
    cells = []
    for key, curve in _curves(scores, agent, ("actor",)).items():
        hs = [h for h in curve if h > 0]
        if len(hs) < 2 or not _enough(curve[hs[0]], curve[hs[-1]]):
            continue
        est = stats.iqm_difference(curve[hs[-1]], curve[hs[0]])
        cells.append(Cell(claim, _name(*key), f"S(H={hs[-1]}) - S(H={hs[0]})", est,
                          _verdict(est, lambda e: e.hi < 0, lambda e: e.lo > 0)))
    return cells


def _paired_cells(scores, scale, claim: int, pairs, statistic: str, equivalence: bool):
    """For each (a_key, b_key, where): the IQM difference S(a) - S(b) against the margin.
    equivalence: supported when the interval lies within +-margin (contradicted when it lies
    outside it); else one-sided: supported when its upper end is at most +margin."""
    cells = []
    for a_key, b_key, where in pairs:
        a, b = scores.get(a_key), scores.get(b_key)
        if a is None or b is None or not _enough(a, b):
            continue
        m = MARGIN * scale[a_key[0]]
        est = stats.iqm_difference(a, b)
        if equivalence:
            verdict = _verdict(est, lambda e: -m <= e.lo and e.hi <= m,
                               lambda e: e.lo > m or e.hi < -m)
        else:
            verdict = _verdict(est, lambda e: e.hi <= m, lambda e: e.lo > m)
        cells.append(Cell(claim, where, f"{statistic} (margin {m:.3g})", est, verdict))
    return cells


def oracle_cells(scores, scale) -> list[Cell]:
    pairs = [(k, (*k[:3], "learned", *k[4:]), _name(*k[:2], k[2], "oracle", *k[4:]))
             for k in scores if k[3] == "oracle" and k[5] > 0]
    return _paired_cells(scores, scale, 2, pairs, "S(oracle) - S(learned)", equivalence=False)


def retrace_cells(scores, scale) -> list[Cell]:
    pairs = [(k, (k[0], k[1], "retrace", "none", k[4], k[5]),
              f"{k[0]}: {k[1].upper()} CE {k[3]} vs Retrace H={k[5]}")
             for k in scores if k[2] == "critic" and k[4] == 1 and k[5] > 0]
    return _paired_cells(scores, scale, 3, pairs, "S(CE) - S(Retrace)", equivalence=True)


def particle_cells(scores, scale) -> list[Cell]:
    pairs = [(k, (*k[:4], 1, k[5]), _name(*k[:5], k[5]) + " vs P=1")
             for k in scores if k[4] > 1 and k[5] > 0]
    return _paired_cells(scores, scale, 6, pairs, "S(P>1) - S(P=1)", equivalence=True)


def variance_cells(tv: pd.DataFrame) -> list[Cell]:
    """From the target-variance suite's metrics (`data.target_variance_frame`): per setting,
    over (run, checkpoint) points, the mean log ratio log(var(Hmax) / var(Hmin)) (supported when
    above 0) and the mean relative change of the target mean |mean(Hmax) - mean(Hmin)| /
    |mean(Hmin)| (supported when below `MARGIN`)."""
    cells = []
    for setting, g in tv.groupby("setting"):
        hs = sorted(g.h.unique())
        if len(hs) < 2:
            continue
        wide = g.pivot_table(index=["run_id", "env_step"], columns=["kind", "h"], values="value")
        var_lo, var_hi = wide[("target_var", hs[0])], wide[("target_var", hs[-1])]
        mean_lo, mean_hi = wide[("target_mean", hs[0])], wide[("target_mean", hs[-1])]
        log_ratio = np.log(np.maximum(var_hi, 1e-12) / np.maximum(var_lo, 1e-12)).to_numpy()
        rel = (np.abs(mean_hi - mean_lo) / np.maximum(np.abs(mean_lo), 1e-8)).to_numpy()
        if not _enough(log_ratio):
            continue
        est = stats.bootstrap([log_ratio], lambda x: x.mean(axis=-1))
        cells.append(Cell(7, f"{setting}: target variance", f"mean log(var H={hs[-1]} / "
                          f"var H={hs[0]}) over checkpoints", est,
                          _verdict(est, lambda e: e.lo > 0, lambda e: e.hi < 0)))
        est = stats.bootstrap([rel], lambda x: x.mean(axis=-1))
        cells.append(Cell(7, f"{setting}: target mean", f"mean |mean H={hs[-1]} - mean "
                          f"H={hs[0]}| / |mean H={hs[0]}| (margin {MARGIN})", est,
                          _verdict(est, lambda e: e.hi <= MARGIN, lambda e: e.lo > MARGIN)))
    return cells


def all_cells(runs: pd.DataFrame, metrics: pd.DataFrame) -> list[Cell]:
    """Every cell of every claim, claims 1-6 for each score. runs: `data.per_run` rows;
    metrics: tidy metric rows."""
    cells: list[Cell] = []
    if not runs.empty:
        for score, name in SCORES.items():
            scores, scale = _scores(runs, score), _scale(runs, score)
            mine = diminishing_cells(scores, "sac", 1)
            mine += oracle_cells(scores, scale)
            mine += retrace_cells(scores, scale)
            mine += degradation_cells({k: v for k, v in scores.items() if k[3] != "learned"},
                                      "sac", 4)
            mine += diminishing_cells(scores, "ddpg", 5) + degradation_cells(scores, "ddpg", 5)
            mine += particle_cells(scores, scale)
            cells += [dataclasses.replace(c, score=name) for c in mine]
        cells += variance_cells(target_variance_frame(metrics, runs))
    return cells


def summarise(cells: list[Cell]) -> str:
    n = {v: sum(c.verdict == v for c in cells) for v in ("supported", "contradicted",
                                                         "inconclusive")}
    if not cells:
        return "not enough data"
    if n["supported"] and n["contradicted"]:
        return "mixed"
    if n["supported"] * 2 > len(cells) and not n["contradicted"]:
        return "supported"
    if n["contradicted"] * 2 > len(cells) and not n["supported"]:
        return "contradicted"
    return "inconclusive"


def table(cells: list[Cell]) -> pd.DataFrame:
    """One row per claim and score: claim, statement, score, verdict, cells (supported /
    contradicted / inconclusive of n), and the evidence: a cell of the verdict's kind, with its
    statistic, estimate and 95% interval."""
    rows = []
    for number, text in CLAIMS.items():
        for score in ([TARGET_SCORE] if number == 7 else list(SCORES.values())):
            mine = [c for c in cells if c.claim == number and c.score == score]
            verdict = summarise(mine)
            counts = ", ".join(f"{sum(c.verdict == v for c in mine)} {v}"
                               for v in ("supported", "contradicted", "inconclusive"))
            if mine:
                shown = next((c for c in mine if c.verdict == verdict), mine[0])
                evidence = f"{shown.where}: {shown.statistic} = {shown.estimate.text(3)}"
            else:
                evidence = ("the results hold no comparison this claim needs with two seeds "
                            "on each side")
            rows.append({"claim": number, "statement": text, "score": score,
                         "verdict": verdict,
                         "cells": f"{counts} (of {len(mine)})" if mine else "0",
                         "evidence": evidence})
    return pd.DataFrame(rows)


def cells_table(cells: list[Cell]) -> pd.DataFrame:
    """Every cell: claim, where, statistic, estimate, CI, seeds, verdict."""
    return pd.DataFrame([{"claim": c.claim, "score": c.score, "where": c.where,
                          "statistic": c.statistic,
                          "estimate": c.estimate.value, "ci_low": c.estimate.lo,
                          "ci_high": c.estimate.hi, "min_seeds": c.estimate.n,
                          "verdict": c.verdict} for c in cells],
                        columns=["claim", "score", "where", "statistic", "estimate", "ci_low",
                                 "ci_high", "min_seeds", "verdict"])

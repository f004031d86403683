"""Every cell of every claim (`all_cells`), a claim's verdict from its cells (`claim_verdict`)
and the two tables the report writes: one row per claim and score (`table`), one per cell
(`cells_table`)."""

from __future__ import annotations

import pandas as pd

from vebench.report import stats
from vebench.report.claims.cells import (
    CLAIMS,
    DIAGNOSTIC_CLAIMS,
    MIN_SEEDS,
    SCORES,
    Cell,
    holding_cells,
    planned_seeds,
    pooled,
)
from vebench.report.claims.diagnostics import gradient_cells, target_cells, timing_cells
from vebench.report.claims.returns import return_cells
from vebench.report.data import target_variance_frame


def all_cells(
    runs: pd.DataFrame, metrics: pd.DataFrame, timings: pd.DataFrame | None = None
) -> list[Cell]:
    """Every cell of every claim, claims 1-6 for each score. runs: `data.per_run` rows;
    metrics: tidy metric rows; timings: `vebench time` rows (`data.Results.timings`), which
    claim 10 prefers to full-run walls."""
    if runs.empty:
        return []
    return (
        return_cells(runs)
        + target_cells(target_variance_frame(metrics, runs))
        + gradient_cells(runs, metrics)
        + timing_cells(runs, timings)
    )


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
    return _seeds_text(_pools_by_part(cells))


def _seeds_text(pools: dict[str, Cell | None]) -> str:
    """`seeds_needed` of a claim's pools (`_pools_by_part`)."""
    found = [p for p in pools.values() if p is not None]
    if not found:
        return ""
    return _planned_text([planned_seeds(p) for p in found])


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
    return _verdict(cells, _pools_by_part(cells))


def _verdict(cells: list[Cell], pools: dict[str, Cell | None]) -> tuple[str, Cell | None]:
    """`claim_verdict` of `cells`, whose pools (`_pools_by_part`) the caller has."""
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
            pools = _pools_by_part(mine)  # each pooled test once per row
            verdict, pool = _verdict(mine, pools)
            decided = [c for c in mine if c.estimate.n >= MIN_SEEDS or _is_timing(c)]
            # With no cell of enough seeds the verdict says "too few seeds"; n is theirs then.
            used = decided or mine
            n = min((c.estimate.n for c in used), default=0)
            if pool is not None:
                evidence = f"{pool.where}: {pool.statistic} = {pool.estimate.text(3)}"
            elif number == 10 and mine:
                evidence = "; ".join(f"{c.where}: {c.note}" for c in mine[:3])
            elif mine:
                evidence = "; ".join(f"{c.where}: {c.estimate.text(3)}" for c in mine[:2])
            else:
                evidence = "the results hold no comparison this claim needs"
            noted = [c for c in mine if c.note]
            planned = _seeds_text(pools)
            held = holding_cells(mine)  # Holm's once per row: counted and quoted
            rows.append(
                {
                    "claim": number,
                    "statement": text,
                    "score": score,
                    "verdict": verdict,
                    "n": n,
                    "cells": _cells_text(mine, decided, held),
                    "diverged": sum(c.diverged for c in used),
                    "seeds_for_power": planned,
                    "evidence": evidence,
                    "reason": reason(verdict, pool, mine, pools, held) + _first_note(noted),
                }
            )
    return pd.DataFrame(rows)


def _cells_text(mine: list[Cell], decided: list[Cell], held: tuple[list[Cell], list[Cell]]) -> str:
    """The row's count of cells: those that hold on their own (Holm) of the `decided` ones
    (enough seeds), and how many were left out for too few. Timings (claim 10) have no test,
    so no Holm count: how many of them are on each side."""
    if not mine:
        return "0"
    if all(_is_timing(c) for c in mine):
        faster = sum(c.verdict == "supported" for c in mine)
        slower = sum(c.verdict == "contradicted" for c in mine)
        return f"{faster} support, {slower} contradict of {len(mine)} (one timing each: no test)"
    support, contradict = map(len, held)
    short = len(mine) - len(decided)
    left_out = f"; {short} with fewer than {MIN_SEEDS} seeds left out" if short and decided else ""
    holding = f"{support} support, {contradict} contradict on their own (Holm)"
    return f"{holding} of {len(decided or mine)}{left_out}"


def _first_note(noted: list[Cell]) -> str:
    """The first cell's note for a claim's row, named by its cell: a note (claim 1's peak H, a
    no-spread note) is one cell's, not the claim's, and the others are in `cells_table`."""
    if not noted:
        return ""
    more = len(noted) - 1
    plural = "s" if more > 1 else ""
    rest = f" (the notes of {more} more cell{plural}: claims_cells)" if more else ""
    first = noted[0]
    named = first.note if first.where in first.note else f"{first.where}: {first.note}"
    return f"; {named}{rest}"


def reason(
    verdict: str,
    pool: Cell | None,
    cells: list[Cell],
    pools: dict[str, Cell | None],
    held: tuple[list[Cell], list[Cell]],
) -> str:
    """One line saying why. pools: the claim's pooled tests by half (`_pools_by_part`); held:
    the cells that support / contradict it on their own (`holding_cells(cells)`)."""
    if not cells:
        return "no configuration pair this claim compares was run"
    if verdict.startswith("too few seeds"):
        return f"fewer than {MIN_SEEDS} seeds in the configurations compared"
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
    return f"the pooled 95% interval {pool.estimate.text(3)} lies {side} the threshold" + (
        _dissent(verdict, held)
    )


DISSENT_SHOWN = 2  # dissenting cells a claim's reason quotes; the rest are in claims_cells


def _dissent(verdict: str, held: tuple[list[Cell], list[Cell]]) -> str:
    """The cells that hold on their own (Holm) against a decided pooled verdict, quoted: the
    pool averages over settings, and a setting where the claim fails must not vanish into a
    'supported' (or the reverse). held: `holding_cells` of the claim's cells."""
    support, contradict = held
    against = {"supported": contradict, "contradicted": support}.get(verdict, [])
    if not against:
        return ""
    side = "contradict" if verdict == "supported" else "support"
    quoted = "; ".join(
        f"{c.where}, {c.statistic} = {c.estimate.text(3)}" for c in against[:DISSENT_SHOWN]
    )
    more = len(against) - DISSENT_SHOWN
    rest = f" and {more} more (claims_cells)" if more > 0 else ""
    count = f"1 cell {side}s" if len(against) == 1 else f"{len(against)} cells {side}"
    return f"; but {count} the claim on its own (Holm): {quoted}{rest}"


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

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

Modules: `cells` (a cell's test and the pooled test), `returns` (claims 1-6), `diagnostics`
(claims 7-10), `verdicts` (every cell, each claim's verdict, the tables).
"""

from vebench.report.claims.cells import (
    CLAIMS,
    CONFIG,
    DIAGNOSTIC_CLAIMS,
    MARGIN,
    MIN_SEEDS,
    SCORES,
    TARGET_SCORE,
    Cell,
    Comparison,
    evaluate,
    holding_cells,
    planned_seeds,
    pooled,
    pooled_sd,
    seed_matrix,
)
from vebench.report.claims.diagnostics import (
    gradient_cells,
    per_run_log_spread,
    target_cells,
    timing_cells,
)
from vebench.report.claims.returns import (
    comparisons,
    particle_pairs,
    return_cells,
    shrinking_gain_weights,
)
from vebench.report.claims.verdicts import (
    all_cells,
    cells_table,
    claim_pools,
    claim_verdict,
    seeds_needed,
    table,
)

__all__ = [
    "CLAIMS",
    "CONFIG",
    "DIAGNOSTIC_CLAIMS",
    "MARGIN",
    "MIN_SEEDS",
    "SCORES",
    "TARGET_SCORE",
    "Cell",
    "Comparison",
    "all_cells",
    "cells_table",
    "claim_pools",
    "claim_verdict",
    "comparisons",
    "evaluate",
    "gradient_cells",
    "holding_cells",
    "particle_pairs",
    "per_run_log_spread",
    "planned_seeds",
    "pooled",
    "pooled_sd",
    "return_cells",
    "seed_matrix",
    "seeds_needed",
    "shrinking_gain_weights",
    "target_cells",
    "timing_cells",
    "table",
]

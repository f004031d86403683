"""The claims' statistics: intervals with known coverage at the suites' seed counts, with and
without seed effects shared between configurations, and one verdict per claim that does not
drift with the number of cells (simulated worlds)."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from vebench.report import claims, stats

RNG_SEED = 7
# Returns like real learning curves: normal, skewed, heavy-tailed, and a run that collapses.
DISTRIBUTIONS = {
    "normal": lambda rng, n: rng.normal(0.0, 1.0, n),
    "lognormal": lambda rng, n: rng.lognormal(0.0, 1.0, n),
    "student-t(2)": lambda rng, n: rng.standard_t(2, n),
    "collapse 20%": lambda rng, n: np.where(
        rng.random(n) < 0.2, rng.uniform(0.0, 0.2, n), rng.normal(0.8, 0.05, n)
    ),
}


def population_iqm(draw, rng) -> float:
    return float(stats.iqm(draw(rng, 2_000_000)))


@pytest.mark.parametrize("n", [3, 5, 9])
@pytest.mark.parametrize("name", list(DISTRIBUTIONS))
def test_both_t_intervals_cover_at_least_90_percent_without_seed_effects(name, n):
    """Two configurations of different shapes (the distribution and a normal one), their IQM
    difference: the 95% interval covers the true difference in >= 90% of 1000 worlds, for
    the claims' interval over common seeds and the independent-samples one alike."""
    rng = np.random.default_rng(RNG_SEED)
    draw, other = DISTRIBUTIONS[name], DISTRIBUTIONS["normal"]
    truth = population_iqm(draw, rng) - population_iqm(other, rng)
    hits = np.zeros(2)
    for _ in range(1000):
        a, b = draw(rng, n), other(rng, n)
        for i, est in enumerate(
            (stats.blocked_contrast(np.c_[a, b], [1.0, -1.0]), stats.contrast([a, b], [1.0, -1.0]))
        ):
            hits[i] += est.lo <= truth <= est.hi
    assert (hits / 1000 >= 0.90).all(), f"{name}, n={n}: coverage {hits / 1000}"


@pytest.mark.parametrize("n", [3, 5, 9])
def test_the_three_horizon_contrast_of_claim_1_covers_too(n):
    rng = np.random.default_rng(RNG_SEED)
    draw = DISTRIBUTIONS["lognormal"]
    weights = claims.shrinking_gain_weights([0, 1, 5])
    shifts = np.array([0.0, 2.0, 3.0])
    truth = float(np.dot(weights, shifts))  # the same shape shifted: IQM differences are shifts
    hits = 0
    for _ in range(1000):
        est = stats.blocked_contrast(np.stack([draw(rng, n) + s for s in shifts], axis=1), weights)
        hits += est.lo <= truth <= est.hi
    assert hits / 1000 >= 0.90


def _seed_effect_world(rng, draw, n: int, sd: float) -> tuple[np.ndarray, float]:
    """Two configurations on n common seeds: A = 1 + x + b_s, B = y - b_s, with x from `draw`
    (centred), y normal and b_s ~ N(0, sd) the seed's effect, of opposite sign in the two (as
    on DDPG InvertedPendulum, where the seed CE fails on is one Retrace balances on). The
    true IQM difference is 1 (every marginal is symmetric about its centre)."""
    x, y, b = draw(rng, n), rng.normal(0.0, 1.0, n), rng.normal(0.0, sd, n)
    return np.c_[1.0 + x + b, y - b], 1.0


SYMMETRIC = ["normal", "student-t(2)"]


@pytest.mark.parametrize("n", [3, 5, 9])
@pytest.mark.parametrize("name", SYMMETRIC)
@pytest.mark.parametrize("seed_sd", [0.0, 3.0])
def test_blocked_intervals_cover_with_and_without_shared_seed_effects(name, n, seed_sd):
    """The claims' interval over common seeds covers the true difference in >= 90% of 1000
    worlds, whether the seeds share an effect or not."""
    rng = np.random.default_rng(RNG_SEED)
    hits = 0
    for _ in range(1000):
        values, truth = _seed_effect_world(rng, DISTRIBUTIONS[name], n, seed_sd)
        est = stats.blocked_contrast(values, [1.0, -1.0])
        hits += est.lo <= truth <= est.hi
    assert hits / 1000 >= 0.90, f"{name}, n={n}, seed sd {seed_sd}: coverage {hits / 1000:.3f}"


@pytest.mark.parametrize("n", [3, 5, 9])
def test_the_independent_samples_interval_does_not_cover_where_seeds_share_effects(n):
    """Why the claims do not use it: with the seed's effect of opposite sign in the two
    configurations, it adds their variances where the difference's is larger."""
    rng = np.random.default_rng(RNG_SEED)
    hits = 0
    for _ in range(1000):
        values, truth = _seed_effect_world(rng, DISTRIBUTIONS["normal"], n, 3.0)
        est = stats.contrast([values[:, 0], values[:, 1]], [1.0, -1.0])
        hits += est.lo <= truth <= est.hi
    assert hits / 1000 < 0.88


def test_blocked_contrast_equals_the_paired_t_interval_and_yuens_by_hand():
    from scipy import stats as sp

    # 3 seeds, nothing trimmed: the paired t interval of the per-seed differences.
    a, b = np.array([4.0, 5.0, 6.5]), np.array([1.0, 2.5, 3.0])
    ci = sp.ttest_rel(a, b).confidence_interval(0.95)
    est = stats.blocked_contrast(np.c_[a, b], [1.0, -1.0])
    assert (est.lo, est.hi) == (pytest.approx(ci.low), pytest.approx(ci.high)) and est.df == 2
    # 8 seeds: trimmed means (2 of 8 per end) 3.25 and 3.5; the columns winsorized at their own
    # 3rd and 6th values, x -> [2, 2, 3, 4, 4, 4, 2, 4], y -> [2, 3, 4, 5, 5, 2, 2, 5];
    # their differences [0, -1, -1, -1, -1, 2, 0, -1] have variance 7.875 / 7 = 1.125, so
    # se^2 = 7 * 1.125 / (4 * 3) = 0.65625 (se 0.810093) on h - 1 = 3 df.
    x = np.array([1.0, 2, 3, 4, 5, 9, 2, 4])
    y = np.array([2.0, 3, 4, 9, 10, 1, 0, 5])
    est = stats.blocked_contrast(np.c_[x, y], [1.0, -1.0])
    assert est.value == pytest.approx(-0.25) and est.df == 3
    assert est.se == pytest.approx(np.sqrt(0.65625))
    assert est.hi == pytest.approx(-0.25 + sp.t.ppf(0.975, 3) * np.sqrt(0.65625))
    # A seed missing in one configuration leaves the contrast: 7 common seeds.
    x_short = x.copy()
    x_short[5] = np.nan
    assert stats.blocked_contrast(np.c_[x_short, y], [1.0, -1.0]).n == 7


def test_a_contrast_equal_on_every_seed_has_no_interval_and_says_so():
    # DDPG CE and Retrace both 250 / 4 / 250: the difference is 0 on each seed (the seed
    # decides, not the method), and a zero spread cannot be turned into an interval.
    ce, retrace = ("ip", "ddpg", "critic", "learned", 1, 1), ("ip", "ddpg", "retrace", "none", 1, 1)
    world = {ce: np.array([250.0, 4.0, 250.0]), retrace: np.array([250.0, 4.0, 250.0])}
    comparison = claims.Comparison(
        3,
        "ip: DDPG CE learned vs Retrace H=1",
        "S(CE) - S(Retrace)",
        ((ce, 1.0), (retrace, -1.0)),
        "below",
        25.0,
        250.0,
    )
    cell = claims.evaluate(comparison, world, {}, "final return", claims.pooled_sd(world))
    assert cell.estimate.value == 0.0 and not cell.estimate.has_interval
    assert cell.verdict == "inconclusive"
    assert cell.note == (
        "the contrast of ip: DDPG CE learned vs Retrace H=1 is 0 on each of its 3 common seeds: "
        "no spread, no interval"
    )


def test_seed_matrix_keeps_the_seeds_every_configuration_has():
    a = pd.Series([1.0, 2.0, 3.0, 4.0], index=[0, 1, 2, 3])
    b = pd.Series([7.0, np.nan, 5.0, 6.0], index=[3, 0, 1, 2])  # seed 0 not finite
    assert claims.seed_matrix({"a": a, "b": b}, ["b", "a"]).tolist() == [
        [5.0, 2.0],
        [6.0, 3.0],
        [7.0, 4.0],
    ]


def test_configurations_without_a_common_seed_get_no_verdict():
    # Seeds 0-1 against seeds 2-3 (a group run on other seeds): nothing to compare seed by seed.
    a, b = pd.Series([1.0, 2.0], index=[0, 1]), pd.Series([3.0, 4.0], index=[2, 3])
    assert claims.seed_matrix({"a": a, "b": b}, ["a", "b"]).shape == (0, 2)
    comparison = claims.Comparison(3, "w", "S(a) - S(b)", (("a", 1.0), ("b", -1.0)), "below", 1, 1)
    cell = claims.evaluate(comparison, {"a": a, "b": b}, {}, "final return")
    assert cell.estimate.n == 0 and cell.verdict == "too few seeds (n = 0)"


def test_the_percentile_bootstrap_does_not_cover_at_three_seeds():
    """Why it is not used: 10 distinct resamples of 3 seeds; its 95% interval covers far less."""
    rng = np.random.default_rng(RNG_SEED)
    draw = DISTRIBUTIONS["student-t(2)"]
    hits = sum(
        (e := stats.iqm_difference(draw(rng, 3) + 1.0, draw(rng, 3))).lo <= 1.0 <= e.hi
        for _ in range(200)
    )
    assert hits / 200 < 0.88


def test_contrast_equals_scipys_yuen_interval():
    from scipy import stats as sp

    a = np.array([1.0, 2, 3, 4, 5, 9, 2, 4])
    b = np.array([2.0, 3, 4, 9, 10, 1, 0, 5])
    ci = sp.ttest_ind(a, b, trim=0.25, equal_var=False).confidence_interval(0.95)
    est = stats.contrast([a, b], [1.0, -1.0])
    assert est.lo == pytest.approx(ci.low) and est.hi == pytest.approx(ci.high)


def test_shrinking_gain_weights_by_hand():
    # H = 0, 1, 3: g0 = S1 - S0, g1 = (S3 - S1) / 2; g0 - g1 = -S0 + 1.5 S1 - 0.5 S3
    assert claims.shrinking_gain_weights([0, 1, 3]) == pytest.approx([-1.0, 1.5, -0.5])


def test_holm_by_hand():
    # sorted 0.001, 0.02, 0.03 against 0.05/3, 0.05/2, 0.05/1: the first two are rejected
    assert stats.holm([0.03, 0.001, 0.02], 0.05) == [True, True, True]
    assert stats.holm([0.04, 0.001, 0.03], 0.05) == [False, True, False]


def _world_cells(rng, settings: int, n: int, difference: float) -> list[claims.Cell]:
    """Claim-2-like cells: S(oracle) - S(learned) should be at most 10% of the scale (100).
    Each setting has its own level; seeds are lognormal around it."""
    cells = []
    for s in range(settings):
        level = 500.0 + 100.0 * s
        oracle = level + difference + 30.0 * (rng.lognormal(0.0, 0.5, n) - 1.0)
        learned = level + 30.0 * (rng.lognormal(0.0, 0.5, n) - 1.0)
        a, b = (f"s{s}", "oracle"), (f"s{s}", "learned")
        scores = {a: oracle, b: learned}
        comparison = claims.Comparison(
            2, f"s{s}", "S(oracle) - S(learned)", ((a, 1.0), (b, -1.0)), "below", 100.0, 1000.0
        )
        cells.append(claims.evaluate(comparison, scores, {}, "final return"))
    return cells


def test_the_verdict_does_not_drift_with_the_number_of_settings():
    """Where the claim holds (the oracle is no better), adding settings keeps a supported claim
    supported: of 300 worlds supported on their first 2 settings, at most 5% are anything else
    on 8; and 'contradicted' stays below the 2.5% error at every size."""
    rng = np.random.default_rng(RNG_SEED)
    verdicts = {2: [], 8: []}
    for _ in range(300):
        cells = _world_cells(rng, 8, 5, difference=0.0)
        for k in verdicts:
            verdicts[k].append(claims.claim_verdict(cells[:k])[0])
    kept = [v8 for v2, v8 in zip(verdicts[2], verdicts[8], strict=True) if v2 == "supported"]
    assert len(kept) > 100
    assert sum(v != "supported" for v in kept) / len(kept) <= 0.05
    for k, vs in verdicts.items():
        assert sum(v == "contradicted" for v in vs) / len(vs) <= 0.025, k
    # More settings: more often supported, never less (the pooled interval narrows).
    rate = {k: sum(v == "supported" for v in vs) / len(vs) for k, vs in verdicts.items()}
    assert rate[8] >= rate[2]


def test_a_reversed_world_is_contradicted():
    rng = np.random.default_rng(RNG_SEED)
    cells = _world_cells(rng, 4, 5, difference=300.0)  # the oracle 30% of the scale better
    assert claims.claim_verdict(cells)[0] == "contradicted"


def test_cells_with_too_few_seeds_get_no_verdict_and_leave_the_pool():
    rng = np.random.default_rng(RNG_SEED)
    cells = _world_cells(rng, 2, 2, difference=0.0)
    assert all(c.verdict == "too few seeds (n = 2)" for c in cells)
    assert claims.claim_verdict(cells)[0] == "too few seeds (n = 2)"


# Three DDPG-like configurations on one setting: two without spread (every seed at the ceiling,
# every seed stuck) and two bimodal ones whose spread they borrow.
CEILING, STUCK = np.full(3, 250.0), np.full(3, 4.0)
BIMODAL_HI, BIMODAL_LO = np.array([4.0, 250.0, 250.0]), np.array([4.0, 4.0, 250.0])
NO_SPREAD_WORLD = {
    ("ip", "ddpg", "actor", "oracle", 1, 1): CEILING,
    ("ip", "ddpg", "actor", "oracle", 1, 10): STUCK,
    ("ip", "ddpg", "critic", "oracle", 1, 1): BIMODAL_HI,
    ("ip", "ddpg", "critic", "oracle", 1, 3): BIMODAL_LO,
    ("ip", "sac", "none", "none", 1, 0): np.array([240.0, 244.0, 248.0]),
}


def test_pooled_sd_by_hand():
    # DDPG: each bimodal sample has mean 168 and squared deviations 164^2 + 2 * 82^2 = 40344,
    # variance 20172 on 2 df; the two flat ones add 0 on 2 df each: 2 * 40344 / 8 = 10086.
    # SAC: one sample, variance (16 + 0 + 16) / 2 = 16.
    spread = claims.pooled_sd(NO_SPREAD_WORLD)
    assert spread[("ip", "ddpg")] == pytest.approx(np.sqrt(10086.0))
    assert spread[("ip", "sac")] == pytest.approx(4.0)


def test_a_contrast_of_samples_without_spread_uses_the_given_spread():
    # Without: the interval of 250 - 4 has zero width. With sd^2 = 10086 for both samples of
    # 3 (and no covariance: neither shows any), w' C w = 2 * 10086 and se^2 = 2 * 20172 / 6 =
    # 6724 (se 82) on 2 df, half width t(0.975, 2) * 82 = 4.302653 * 82 = 352.8175.
    bare = stats.blocked_contrast(np.c_[CEILING, STUCK], [1.0, -1.0])
    assert (bare.lo, bare.hi) == (246.0, 246.0)
    sd = np.sqrt(10086.0)
    est = stats.blocked_contrast(np.c_[CEILING, STUCK], [1.0, -1.0], [sd, sd])
    assert est.se == pytest.approx(82.0) and est.df == 2
    assert est.lo == pytest.approx(246.0 - 352.8175, abs=1e-3)
    assert est.hi == pytest.approx(246.0 + 352.8175, abs=1e-3)
    # A sample with spread keeps its own; a sample without spread and without a given one
    # leaves no spread anywhere: no interval (and no verdict), not a zero-width one.
    with_one = stats.blocked_contrast(np.c_[BIMODAL_HI, STUCK], [1.0, -1.0], [sd, np.nan])
    assert with_one.se == pytest.approx(np.sqrt(20172.0 / 3))
    flat = stats.blocked_contrast(np.c_[CEILING, STUCK], [1.0, -1.0], [np.nan, np.nan])
    assert not flat.has_interval
    # The independent-samples interval borrows the same way: Welch df 4, half width 227.668.
    independent = stats.contrast([CEILING, STUCK], [1.0, -1.0], [sd, sd])
    assert independent.se == pytest.approx(82.0) and independent.df == pytest.approx(4.0)
    assert independent.hi == pytest.approx(246.0 + 227.668, abs=1e-3)


def test_a_cell_of_flat_configurations_says_whose_spread_it_used():
    hi, lo = ("ip", "ddpg", "actor", "oracle", 1, 1), ("ip", "ddpg", "actor", "oracle", 1, 10)
    comparison = claims.Comparison(
        5, "ip: DDPG AE", "S(H=10) - S(H=1)", ((lo, 1.0), (hi, -1.0)), "below", 0.0, 250.0
    )
    spread = claims.pooled_sd(NO_SPREAD_WORLD)
    cell = claims.evaluate(comparison, NO_SPREAD_WORLD, {}, "final return", spread)
    assert cell.estimate.value == -246.0
    assert cell.estimate.hi == pytest.approx(-246.0 + 352.8175, abs=1e-3)
    # p = t.cdf(-246 / 82, 2) = 0.5 - 3 / (2 sqrt(11)) = 0.047733 > 0.025: three seeds on each
    # side of a collapse do not decide it on their own, with a spread borrowed from elsewhere.
    assert cell.verdict == "inconclusive"
    assert cell.p_support == pytest.approx(0.047733, abs=1e-5)
    assert "2 of 2 configurations without spread" in cell.note and "sd 100" in cell.note
    # The pooled test over this one cell (oriented: negated, over the scale 250) borrows the
    # same spread.
    pool = claims.pooled([cell])
    assert pool.where == "pooled over 1 cell"
    assert pool.estimate.lo == pytest.approx((246.0 - 352.8175) / 250.0, abs=1e-5)
    assert pool.verdict == "inconclusive"


def test_the_no_spread_note_judges_the_common_seeds_the_statistic_uses():
    # The H = 1 configuration has a fourth seed that its partner lacks. On the common seeds 0-2
    # it is flat (250 each), so the statistic borrows the DDPG spread for it: the note says so
    # although its own four seeds have spread. The H = 10 one has spread on seeds 0-2.
    hi, lo = ("ip", "ddpg", "actor", "oracle", 1, 1), ("ip", "ddpg", "actor", "oracle", 1, 10)
    world = dict(NO_SPREAD_WORLD)
    world[hi] = pd.Series([250.0, 250.0, 250.0, 4.0], index=[0, 1, 2, 3])
    world[lo] = pd.Series(BIMODAL_LO, index=[0, 1, 2])
    comparison = claims.Comparison(
        5, "ip: DDPG AE", "S(H=10) - S(H=1)", ((lo, 1.0), (hi, -1.0)), "below", 0.0, 250.0
    )
    spread = claims.pooled_sd(world)
    cell = claims.evaluate(comparison, world, {}, "final return", spread)
    assert cell.estimate.n == 3
    assert cell.note.startswith("1 of 2 configurations without spread (all common seeds equal)")
    sd = spread[("ip", "ddpg")]
    assert f"sd {sd:.3g}" in cell.note
    # It is the borrowed spread that is in the interval: var(BIMODAL_LO) + sd^2 (no
    # covariance with a flat column), se^2 = 2 (var + sd^2) / 6.
    expected = np.sqrt(2 * (np.var(BIMODAL_LO, ddof=1) + sd**2) / 6)
    assert cell.estimate.se == pytest.approx(expected)
    # Without a spread to borrow the note is silent.
    assert claims.evaluate(comparison, world, {}, "final return").note == ""


# Seeds 0-2 of two configurations; the per-seed differences 3, 2, 4 have variance 1.
A_HIGH, A_LOW = np.array([4.0, 5.0, 6.0]), np.array([1.0, 3.0, 2.0])
HIGH_LOW = np.c_[A_HIGH, A_LOW]


def test_seeds_for_power_by_hand():
    # Contrast 3, w' C w = 1 + 1 - 2 * 0.5 = 1. At n seeds h = n - 2 floor(n / 4) are kept,
    # se^2 = (n - 1) / (h (h - 1)) on h - 1 df; 80% power needs 3 / se >= t(0.975, df) +
    # t(0.8, df):
    #   n = 3: h 3, se^2 2/6,   3 / se = 5.196 < 4.303 + 1.061 = 5.363
    #   n = 5: h 3, se^2 4/6,   3 / se = 3.674 < 5.363
    #   n = 6: h 4, se^2 5/12,  3 / se = 4.648 >= 3.182 + 0.978 = 4.161   -> 6
    #   n = 8: h 4, se^2 7/12,  3 / se = 3.928 < 4.161
    #   n = 9: h 5, se^2 8/20,  3 / se = 4.743 >= 2.776 + 0.941 = 3.717   -> 9 from 8 on
    assert stats.seeds_for_power(HIGH_LOW, [1.0, -1.0], "above", 0.0) == 6
    assert stats.seeds_for_power(HIGH_LOW, [1.0, -1.0], "above", 0.0, min_n=8) == 9
    # Contradiction is projected the same way, from the side the value lies on ...
    assert stats.seeds_for_power(HIGH_LOW, [1.0, -1.0], "above", 6.0) == 6
    # ... and 'within' measures the gap to the nearer bound (|3| against +-6: gap 3).
    assert stats.seeds_for_power(HIGH_LOW, [1.0, -1.0], "within", 6.0) == 6
    # No n is enough: an estimate on its bound, or a cap below the n needed.
    assert stats.seeds_for_power(HIGH_LOW, [1.0, -1.0], "above", 3.0) is None
    assert stats.seeds_for_power(HIGH_LOW, [1.0, -1.0], "above", 0.0, max_n=5) is None
    # Seeds whose differences are all equal (the seed effect is the whole spread) leave
    # nothing to project from.
    assert stats.seeds_for_power(np.c_[A_HIGH, A_HIGH - 3], [1.0, -1.0], "above", 0.0) is None


def test_seeds_for_power_of_samples_without_spread_use_the_given_spread():
    # 250 - 4 = 246 with sd^2 = 10086 for both: w' C w = 20172, se^2 = (n - 1) 20172 / (h (h -
    # 1)) on h - 1 df:
    #   n = 10: h 6, se 77.79, 246 / se = 3.162 < 2.571 + 0.920 = 3.490 (df 5)
    #   n = 11: h 7, se 69.30, 246 / se = 3.550 >= 2.447 + 0.906 = 3.353 (df 6) -> 11
    sd = np.sqrt(10086.0)
    flat = np.c_[CEILING, STUCK]
    assert stats.seeds_for_power(flat, [1.0, -1.0], "below", 0.0, [sd, sd]) == 11
    # Without a spread to borrow there is nothing to project.
    assert stats.seeds_for_power(flat, [1.0, -1.0], "below", 0.0) is None


def test_a_claims_seeds_for_power_is_its_pooled_tests():
    hi, lo = ("ip", "sac", "critic", "oracle", 1, 1), ("ip", "sac", "critic", "oracle", 1, 3)
    world = {hi: A_HIGH, lo: A_LOW}
    comparison = claims.Comparison(1, "ip", "S(1) - S(3)", ((hi, 1.0), (lo, -1.0)), "above", 0, 1)
    cell = claims.evaluate(comparison, world, {}, "final return", claims.pooled_sd(world))
    assert claims.planned_seeds(cell) == 6
    assert claims.seeds_needed([cell]) == "6"  # the pool of one cell over the scale 1
    far = dataclasses.replace(cell, comparison=dataclasses.replace(comparison, threshold=3.0))
    assert claims.seeds_needed([far]) == "more than 100"
    assert claims.seeds_needed([dataclasses.replace(cell, comparison=None)]) == ""


def test_a_vanished_gradient_spread_is_a_measurement_by_hand():
    # Runs (setting, agent, expansion, model, particles, horizon) and their per-interval actor
    # gradient spreads. A 0 is an interval whose every update had a zero gradient: it enters
    # the run's mean (old rule: dropped, so d1 would have been log 0.5, from one interval of
    # two). A NaN interval is skipped. d2's spread is 0 in every interval: it takes the
    # smallest per-run value of DDPG on ip (log 0.25), not SAC's or another setting's.
    config = {
        "a1": ("ip", "ddpg", "actor", "oracle", 1, 1),
        "a2": ("ip", "ddpg", "actor", "oracle", 1, 1),
        "d1": ("ip", "ddpg", "actor", "oracle", 1, 30),
        "d2": ("ip", "ddpg", "actor", "oracle", 1, 30),
        "d3": ("ip", "ddpg", "actor", "oracle", 1, 30),
        "s1": ("ip", "sac", "actor", "oracle", 1, 30),
        "c1": ("cp", "ddpg", "actor", "oracle", 1, 30),
    }
    spreads = {
        "a1": [1.0, 3.0],  # log 2
        "a2": [4.0, 4.0],  # log 4
        "d1": [0.0, 0.5],  # log 0.25
        "d2": [0.0, 0.0],  # vanished: log 0.25, the smallest of DDPG on ip
        "d3": [np.nan, 1.0],  # log 1
        "s1": [0.01, 0.01],
        "c1": [0.001, 0.001],
    }
    seed = {"a1": 0, "a2": 1, "d1": 0, "d2": 1, "d3": 2, "s1": 0, "c1": 0}
    runs = pd.DataFrame(
        [(r, seed[r], *key) for r, key in config.items()],
        columns=["run_id", "seed", *claims.CONFIG],
    )
    metrics = pd.DataFrame(
        [(r, "actor_grad_std", v) for r, vs in spreads.items() for v in vs],
        columns=["run_id", "metric", "value"],
    )
    per_run, vanished = claims.per_run_log_spread(metrics, runs)
    h30 = config["d1"]
    assert sorted(per_run[h30]) == pytest.approx(sorted(np.log([0.25, 0.25, 1.0])))
    assert sorted(per_run[config["a1"]]) == pytest.approx(np.log([2.0, 4.0]))
    assert vanished[h30] == 1 and vanished[config["a1"]] == 0
    # The cell, on the seeds both horizons have (0 and 1): the mean at H=30 minus at H=1,
    # (ln 0.25 + ln 0.25) / 2 - (ln 2 + ln 4) / 2 = -1.386294 - 1.039721 = -2.426015.
    cells = {c.where: c for c in claims.gradient_cells(runs, metrics)}
    cell = cells["ip: DDPG AE oracle (actor)"]
    assert cell.estimate.value == pytest.approx(-2.426015, abs=1e-6)
    assert cell.note.startswith("1 run(s) whose actor gradient vanished")
    assert cell.verdict == "too few seeds (n = 2)"


def test_a_claim_of_two_halves_gives_each_half_in_its_reason():
    # Three runs, one checkpoint each, targets at H = 0 and H = 30. The variance grows by
    # e^1, e^2, e^3 (log ratios 1, 2, 3: mean 2, sd 1, interval 2 +- 4.302653 / sqrt(3) =
    # [-0.484, 4.484], across 0); the mean moves from 10 to 5, 6, 4 (relative changes 0.5, 0.4,
    # 0.6: 0.5 +- 4.302653 * 0.1 / sqrt(3) = [0.252, 0.748], above the margin 0.1).
    rows = []
    for seed, mean_30 in enumerate((5.0, 6.0, 4.0)):
        for h, var, mean in ((0, 1.0, 10.0), (30, float(np.exp(seed + 1)), mean_30)):
            for kind, value in (("target_var", var), ("target_mean", mean), ("wasserstein", 1.0)):
                rows.append(
                    dict(setting="ip", run_id=f"r{seed}", seed=seed, env_step=1000, h=h)
                    | dict(kind=kind, value=value)
                )
    cells = claims.target_cells(pd.DataFrame(rows))
    seven = [c for c in cells if c.claim == 7]
    assert claims.claim_verdict(seven) == ("contradicted", None)
    row = claims.table(cells).set_index("claim").loc[7]
    assert row.verdict == "contradicted"
    # Each half as it is pooled: oriented so that the claim holds above its threshold (the
    # mean half, a 'below 0.1' cell, negated).
    assert row.reason == (
        "the mean half contradicted, pooled -0.500 [-0.748, -0.252] (claim's side: above -0.1); "
        "the variance half inconclusive, pooled 2.000 [-0.484, 4.484] (claim's side: above 0) "
        "(the claim needs both)"
    )


def test_a_curve_short_of_the_long_horizons_does_not_test_the_long_horizon_claims():
    # SAC-AE oracle run at H = 1 and 3 only (a study in progress): the paper's claims 4 and 8
    # are about its longer horizons (H >= 10), where it says AE degrades, so no cell; once
    # H = 10 is in, the cell compares H = 10 with H = 1.
    def key(h):
        return ("ip", "sac", "actor", "oracle", 1, h)

    seeds = pd.Series([1.0, 2.0, 3.0], index=[0, 1, 2])
    short = {key(1): seeds, key(3): seeds + 1}
    scale = {"ip": 250.0}
    assert [c for c in claims.comparisons(short, scale) if c.claim == 4] == []
    (cell,) = [c for c in claims.comparisons({**short, key(10): seeds}, scale) if c.claim == 4]
    assert cell.statistic == "S(H=10) - S(H=1)"
    assert [k for k, _ in cell.terms] == [key(10), key(1)]
    # Claim 8's gradient cells follow the same rule.
    runs = pd.DataFrame(
        [(f"r{h}{s}", s, *key(h)) for h in (1, 3, 10) for s in range(3)],
        columns=["run_id", "seed", *claims.CONFIG],
    )
    metrics = pd.DataFrame(
        [(r, "actor_grad_std", 1.0 + s) for r, s in zip(runs.run_id, runs.seed, strict=True)],
        columns=["run_id", "metric", "value"],
    )
    assert claims.gradient_cells(runs[runs.horizon < 10], metrics) == []
    assert [c.where for c in claims.gradient_cells(runs, metrics)] == ["ip: SAC AE oracle (actor)"]


def test_a_horizon_still_waiting_for_seeds_leaves_its_curve_in_claim_1():
    # SAC-CE oracle on 3 seeds at H = 0, 1, 3 and on seed 0 alone at H = 5 (a group run a
    # seed at a time). With H = 5 in, the common seeds would be {0}: the whole curve would
    # leave claim 1. H = 5 waits; the cell is the contrast over H = 0, 1, 3, per seed
    # S1 - S0 - (S3 - S1) / 2 = 8, 8, 7.5: mean 7.8333, sd 0.288675, se 0.166667, t(0.975, 2)
    # = 4.302653, interval 7.8333 +- 0.717109.
    def key(h):
        return ("cp", "sac", "critic" if h else "none", "oracle" if h else "none", 1, h)

    seeds = [0, 1, 2]
    scores = {
        key(0): pd.Series([0.0, 1.0, 2.0], index=seeds),
        key(1): pd.Series([10.0, 11.0, 12.0], index=seeds),
        key(3): pd.Series([14.0, 15.0, 17.0], index=seeds),
        key(5): pd.Series([40.0], index=[0]),
    }
    (c,) = [c for c in claims.comparisons(scores, {"cp": 100.0}) if c.claim == 1]
    assert [k for k, _ in c.terms] == [key(0), key(1), key(3)]
    assert c.statistic.endswith("(H = 0,1,3); H=5 waits (1 of 3 seeds)")
    cell = claims.evaluate(c, scores, {}, "final return")
    assert cell.estimate.n == 3
    assert cell.estimate.value == pytest.approx(7.833333, abs=1e-6)
    assert (cell.estimate.lo, cell.estimate.hi) == pytest.approx((7.116224, 8.550442), abs=1e-5)
    assert cell.verdict == "supported"
    # With H = 1 and 3 on seed 0 alone too, too little is settled for a contrast: the cell
    # keeps every H and is too few seeds (counted as left out), rather than vanish.
    short = {**scores, key(1): scores[key(1)].iloc[:1], key(3): scores[key(3)].iloc[:1]}
    (c,) = [c for c in claims.comparisons(short, {"cp": 100.0}) if c.claim == 1]
    assert [k for k, _ in c.terms] == [key(0), key(1), key(3), key(5)]
    assert claims.evaluate(c, short, {}, "final return").verdict == "too few seeds (n = 1)"
    # A diverged run is a recorded run: H = 5 with seeds 1 and 2 diverged (NaN) stays in.
    scores[key(5)] = pd.Series([40.0, np.nan, np.nan], index=seeds)
    (c,) = [c for c in claims.comparisons(scores, {"cp": 100.0}) if c.claim == 1]
    assert [k for k, _ in c.terms] == [key(0), key(1), key(3), key(5)]
    assert "waits" not in c.statistic


def test_claim_4_compares_the_longest_settled_horizon():
    # SAC-AE oracle on 3 seeds at H = 1, 3, 10 and seed 0 alone at H = 20: the cell compares
    # H = 10 with H = 1 and names H = 20 as waiting. With H = 10 itself on one seed, the
    # settled curve no longer reaches the long horizons: the cell keeps H = 10 (too few seeds,
    # so it is counted as left out) rather than vanish.
    def key(h):
        return ("ip", "sac", "actor", "oracle", 1, h)

    seeds = pd.Series([1.0, 2.0, 3.0], index=[0, 1, 2])
    scale = {"ip": 250.0}
    scores = {key(1): seeds, key(3): seeds, key(10): seeds - 1, key(20): seeds.iloc[:1]}
    (cell,) = [c for c in claims.comparisons(scores, scale) if c.claim == 4]
    assert cell.statistic == "S(H=10) - S(H=1); H=20 waits (1 of 3 seeds)"
    del scores[key(20)]
    scores[key(10)] = seeds.iloc[:1]
    (cell,) = [c for c in claims.comparisons(scores, scale) if c.claim == 4]
    assert cell.statistic == "S(H=10) - S(H=1)"
    assert claims.evaluate(cell, scores, {}, "final return").verdict == "too few seeds (n = 1)"


def test_claim_8_compares_the_longest_settled_horizon():
    # SAC-AE oracle on 3 seeds at H = 1, 3, 10 and seed 0 alone at H = 20, as in
    # test_claim_4_compares_the_longest_settled_horizon: the gradient cell compares H = 10 with
    # H = 1 and names H = 20 as waiting, rather than leave the claim with one common seed.
    # Actor spreads (one interval per run): 1 at H = 1 and 3; e^2, e^2.5, e^3 at H = 10 for
    # seeds 0, 1, 2. Log differences 2, 2.5, 3: mean 2.5, sd 0.5, interval 2.5 +- 4.302653 *
    # 0.5 / sqrt(3) = [1.257931, 3.742069], above 0.
    def key(h):
        return ("ip", "sac", "actor", "oracle", 1, h)

    spread = {1: [1.0] * 3, 3: [1.0] * 3, 10: list(np.exp([2.0, 2.5, 3.0])), 20: [50.0]}
    runs = pd.DataFrame(
        [(f"r{h}-{s}", s, *key(h)) for h, vs in spread.items() for s in range(len(vs))],
        columns=["run_id", "seed", *claims.CONFIG],
    )
    metrics = pd.DataFrame(
        [(f"r{h}-{s}", "actor_grad_std", v) for h, vs in spread.items() for s, v in enumerate(vs)],
        columns=["run_id", "metric", "value"],
    )
    (cell,) = claims.gradient_cells(runs, metrics)
    assert cell.statistic == ("log mean actor_grad_std: H=10 minus H=1; H=20 waits (1 of 3 seeds)")
    assert cell.estimate.n == 3
    assert cell.estimate.value == pytest.approx(2.5, abs=1e-9)
    assert (cell.estimate.lo, cell.estimate.hi) == pytest.approx((1.257931, 3.742069), abs=1e-5)
    assert cell.verdict == "supported"


def test_a_claims_row_names_the_cell_its_note_comes_from():
    # Two CE oracle curves (settings a and b); each claim-1 cell carries its own peak note.
    # The claim's row quotes the first and names it, and counts the other.
    rows = []
    for setting, gains in (("a", (0.0, 10.0, 12.0)), ("b", (0.0, 5.0, 9.0))):
        for i, (h, s) in enumerate(zip((0, 1, 3), gains, strict=True)):
            exp, model = ("critic", "oracle") if h else ("none", "none")
            for seed, noise in enumerate(((0.0, 0.5, 1.0), (1.0, 3.0, 2.0), (2.0, 1.0, 4.0))):
                rows.append((setting, "sac", exp, model, 1, h, seed, s + noise[i], 0.0))
    runs = pd.DataFrame(rows, columns=[*claims.CONFIG, "seed", "final", "auc"])
    runs["status"] = "complete"
    cells = [c for c in claims.return_cells(runs) if c.claim == 1 and c.score == "final return"]
    assert [c.note.split(" (")[0] for c in cells] == ["peak at H = 3", "peak at H = 3"]
    table = claims.table(cells)
    (reason,) = table[(table.claim == 1) & (table.score == "final return")].reason
    assert reason.endswith(
        f"; a: SAC CE oracle: {cells[0].note} (the notes of 1 more cell: claims_cells)"
    )


def test_a_claims_reason_quotes_a_cell_that_holds_against_its_pooled_verdict():
    # Claim 4 on two settings. ip: AE collapses, S(H=10) - S(H=1) per seed -190, -198, -206
    # (supports). cp: AE learns faster at H = 10, differences 20, 21, 22: mean 21, sd 1, the
    # paired interval 21 +- 4.302653 / sqrt(3) = [18.516, 23.484], above 0 with one-sided
    # p = 3.8e-4 (t = 36.4 on 2 df), below Holm's 0.05 / 2: it contradicts on its own. The
    # pool (0.792 and -0.042 of the scales) still supports the claim, and the reason says both.
    def key(setting, h):
        return (setting, "sac", "actor", "oracle", 1, h)

    world = {
        key("ip", 1): np.array([200.0, 210.0, 220.0]),
        key("ip", 10): np.array([10.0, 12.0, 14.0]),
        key("cp", 1): np.array([410.0, 411.0, 412.0]),
        key("cp", 10): np.array([430.0, 432.0, 434.0]),
    }
    cells = [
        claims.evaluate(
            claims.Comparison(
                4,
                f"{s}: SAC AE oracle",
                "S(H=10) - S(H=1)",
                ((key(s, 10), 1.0), (key(s, 1), -1.0)),
                "below",
                0.0,
                scale,
            ),
            world,
            {},
            "final return",
        )
        for s, scale in (("ip", 250.0), ("cp", 500.0))
    ]
    assert [c.verdict for c in cells] == ["supported", "contradicted"]

    def row_of(cells):
        table = claims.table(cells)
        (row,) = table[(table.claim == 4) & (table.score == "final return")].itertuples()
        return row

    row = row_of(cells)
    assert row.verdict == "supported"
    assert row.cells == "1 support, 1 contradict on their own (Holm) of 2"
    assert row.reason.startswith("the pooled 95% interval ")
    assert row.reason.endswith(
        "lies on the claim's side of the threshold; but 1 cell contradicts the claim on its own "
        "(Holm): cp: SAC AE oracle, S(H=10) - S(H=1) = 21.000 [18.516, 23.484]"
    )
    # Without the dissenting setting the reason is the pooled interval alone.
    assert row_of(cells[:1]).reason.endswith("lies on the claim's side of the threshold")

"""The claims' statistics: intervals with known coverage at the suites' seed counts, and one
verdict per claim that does not drift with the number of cells (simulated worlds)."""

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
def test_yuen_welch_intervals_cover_at_least_90_percent(name, n):
    """Two configurations of different shapes (the distribution and a normal one), their IQM
    difference: the 95% interval covers the true difference in >= 90% of 1000 worlds."""
    rng = np.random.default_rng(RNG_SEED)
    draw, other = DISTRIBUTIONS[name], DISTRIBUTIONS["normal"]
    truth = population_iqm(draw, rng) - population_iqm(other, rng)
    hits = 0
    for _ in range(1000):
        est = stats.contrast([draw(rng, n), other(rng, n)], [1.0, -1.0])
        hits += est.lo <= truth <= est.hi
    assert hits / 1000 >= 0.90, f"{name}, n={n}: coverage {hits / 1000:.3f}"


@pytest.mark.parametrize("n", [3, 5, 9])
def test_the_three_horizon_contrast_of_claim_1_covers_too(n):
    rng = np.random.default_rng(RNG_SEED)
    draw = DISTRIBUTIONS["lognormal"]
    weights = claims.shrinking_gain_weights([0, 1, 5])
    shifts = np.array([0.0, 2.0, 3.0])
    truth = float(np.dot(weights, shifts))  # the same shape shifted: IQM differences are shifts
    hits = 0
    for _ in range(1000):
        est = stats.contrast([draw(rng, n) + s for s in shifts], weights)
        hits += est.lo <= truth <= est.hi
    assert hits / 1000 >= 0.90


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
    # 3: se^2 = 2 * 10086 / 3 = 6724 (se 82), Welch df = 6724^2 / (2 * 3362^2 / 2) = 4, half
    # width t(0.975, 4) * 82 = 2.776445 * 82 = 227.668.
    bare = stats.contrast([CEILING, STUCK], [1.0, -1.0])
    assert (bare.lo, bare.hi) == (246.0, 246.0)
    sd = np.sqrt(10086.0)
    est = stats.contrast([CEILING, STUCK], [1.0, -1.0], [sd, sd])
    assert est.se == pytest.approx(82.0) and est.df == pytest.approx(4.0)
    assert est.lo == pytest.approx(246.0 - 227.668, abs=1e-3)
    assert est.hi == pytest.approx(246.0 + 227.668, abs=1e-3)
    # A sample with spread keeps its own; a sample without spread and without a given one
    # leaves no spread anywhere: no interval (and no verdict), not a zero-width one.
    assert stats.contrast([BIMODAL_HI, STUCK], [1.0, -1.0], [sd, float("nan")]).se == (
        pytest.approx(np.sqrt(20172.0 / 3))
    )
    assert not stats.contrast([CEILING, STUCK], [1.0, -1.0], [np.nan, np.nan]).has_interval


def test_a_cell_of_flat_configurations_says_whose_spread_it_used():
    hi, lo = ("ip", "ddpg", "actor", "oracle", 1, 1), ("ip", "ddpg", "actor", "oracle", 1, 10)
    comparison = claims.Comparison(
        5, "ip: DDPG AE", "S(H=10) - S(H=1)", ((lo, 1.0), (hi, -1.0)), "below", 0.0, 250.0
    )
    spread = claims.pooled_sd(NO_SPREAD_WORLD)
    cell = claims.evaluate(comparison, NO_SPREAD_WORLD, {}, "final return", spread)
    assert cell.estimate.value == -246.0
    assert cell.estimate.hi == pytest.approx(-246.0 + 227.668, abs=1e-3)
    # p = t.cdf(-246 / 82, 4) = t.cdf(-3, 4) = 0.019971 < 0.025
    assert cell.verdict == "supported"
    assert cell.p_support == pytest.approx(0.019971, abs=1e-5)
    assert "2 of 2 configurations without spread" in cell.note and "sd 100" in cell.note
    # The pooled test over this one cell (oriented: negated, over the scale 250) borrows the
    # same spread.
    pool = claims.pooled([cell])
    assert pool.estimate.lo == pytest.approx((246.0 - 227.668) / 250.0, abs=1e-5)
    assert pool.verdict == "supported"


A_HIGH, A_LOW = np.array([4.0, 5.0, 6.0]), np.array([1.0, 2.0, 3.0])


def test_seeds_for_power_by_hand():
    # Contrast 3, each sample's sd 1. At n seeds h = n - 2 floor(n / 4) are kept, the contrast's
    # se^2 = 2 (n - 1) / (h (h - 1)) and Welch df = 2 (h - 1); 80% power needs
    # 3 / se >= t(0.975, df) + t(0.8, df):
    #   n = 3: h 3, se^2 2/3,    3 / se = 3.674 < 2.776 + 0.941 = 3.717
    #   n = 6: h 4, se^2 10/12,  3 / se = 3.286 < 2.447 + 0.906 = 3.353
    #   n = 7: h 5, se^2 12/20,  3 / se = 3.873 >= 2.306 + 0.889 = 3.195   -> 7
    #   n = 8: h 4, se^2 14/12,  3 / se = 2.777 < 3.353
    #   n = 9: h 5, se^2 16/20,  3 / se = 3.354 >= 3.195                   -> 9 from 8 on
    assert stats.seeds_for_power([A_HIGH, A_LOW], [1.0, -1.0], "above", 0.0) == 7
    assert stats.seeds_for_power([A_HIGH, A_LOW], [1.0, -1.0], "above", 0.0, min_n=8) == 9
    # Contradiction is projected the same way, from the side the value lies on ...
    assert stats.seeds_for_power([A_HIGH, A_LOW], [1.0, -1.0], "above", 6.0) == 7
    # ... and 'within' measures the gap to the nearer bound (|3| against +-6: gap 3).
    assert stats.seeds_for_power([A_HIGH, A_LOW], [1.0, -1.0], "within", 6.0) == 7
    # No n is enough: an estimate on its bound, or a cap below the n needed.
    assert stats.seeds_for_power([A_HIGH, A_LOW], [1.0, -1.0], "above", 3.0) is None
    assert stats.seeds_for_power([A_HIGH, A_LOW], [1.0, -1.0], "above", 0.0, max_n=6) is None


def test_seeds_for_power_of_samples_without_spread_use_the_given_spread():
    # 250 - 4 = 246 with sd^2 = 10086 for both: se^2 = 2 (n - 1) 10086 / (h (h - 1)):
    #   n = 7:  h 5, se 77.79, 246 / se = 3.162 < 3.195 (df 8)
    #   n = 10: h 6, se 77.79, 246 / se = 3.162 >= 2.228 + 0.879 = 3.107 (df 10) -> 10
    sd = np.sqrt(10086.0)
    assert stats.seeds_for_power([CEILING, STUCK], [1.0, -1.0], "below", 0.0, [sd, sd]) == 10
    # Without a spread to borrow there is nothing to project.
    assert stats.seeds_for_power([CEILING, STUCK], [1.0, -1.0], "below", 0.0) is None


def test_a_claims_seeds_for_power_is_its_pooled_tests():
    hi, lo = ("ip", "sac", "critic", "oracle", 1, 1), ("ip", "sac", "critic", "oracle", 1, 3)
    world = {hi: A_HIGH, lo: A_LOW}
    comparison = claims.Comparison(1, "ip", "S(1) - S(3)", ((hi, 1.0), (lo, -1.0)), "above", 0, 1)
    cell = claims.evaluate(comparison, world, {}, "final return", claims.pooled_sd(world))
    assert claims.planned_seeds(cell) == 7
    assert claims.seeds_needed([cell]) == "7"  # the pool of one cell over the scale 1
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
    runs = pd.DataFrame(
        [(r, *key) for r, key in config.items()], columns=["run_id", *claims.CONFIG]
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
    # The cell: IQM (with 2 and 3 samples, the mean) at H=30 minus at H=1:
    # (2 ln 0.25 + ln 1) / 3 - (ln 2 + ln 4) / 2 = -0.924196 - 1.039721 = -1.963917.
    cells = {c.where: c for c in claims.gradient_cells(runs, metrics)}
    cell = cells["ip: DDPG AE oracle (actor)"]
    assert cell.estimate.value == pytest.approx(-1.963917, abs=1e-6)
    assert cell.note.startswith("1 run(s) whose actor gradient vanished")
    assert cell.verdict == "too few seeds (n = 2)"

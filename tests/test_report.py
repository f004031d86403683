"""Reports on synthetic results: two small worlds written through the real store, one where every
conclusion of the paper holds by construction and one where each is reversed. The claims
table must find exactly that; the time table must show the wall times put in; every figure
must exist with its panels and lines; an empty or partial directory must say what is missing.
Nothing here trains."""

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from vebench import results, timing
from vebench.cli import app
from vebench.experiment import run_rows, tidy_metrics
from vebench.report import claims, coverage, data, figures, stats, timetable, write
from vebench.spec import RunSpec, run_id
from vebench.train import TrainResult

SEEDS = (0, 1, 2, 3, 4)
HORIZONS = (0, 1, 3, 5, 10)
STEPS = np.array([1000, 2000, 3000, 4000])  # evaluation points
PROV = {
    "git_commit": "abc123",
    "versions": '{"jax": "0.10.2"}',
    "device": "cpu:cpu",
    "host_cpu": "x86_64",
}


def wall(spec: RunSpec) -> float:
    """Synthetic wall time: 20 s compile + 80 s + 10 s per horizon step."""
    return 100.0 + 10.0 * spec.horizon


def add_group(
    out,
    spec: RunSpec,
    final_of_seed,
    diverged_seed=None,
    extra=None,
    wall_s=None,
    seeds=SEEDS,
    tags=None,
    prov=None,
) -> None:
    """Write one seed group through the store. Each run's learning curve rises linearly to its
    final return; `extra` adds metrics: name -> value(seed, step index); `tags`: the run rows'
    suite and scale (default a synthetic suite that no file defines)."""
    spec = spec.resolve()
    finals = np.array([final_of_seed(s) for s in seeds])
    ramp = (np.arange(1, len(STEPS) + 1) / len(STEPS))[:, None]
    metrics = {
        "env_steps": np.repeat(STEPS[:, None], len(seeds), 1).astype(float),
        "eval_return": ramp * finals[None],
        "diverged": np.zeros((len(STEPS), len(seeds))),
        "diverged_step": np.full((len(STEPS), len(seeds)), -1.0),
        "critic_grad_mean": np.full((len(STEPS), len(seeds)), 0.1 * (1 + spec.horizon)),
        "critic_grad_std": np.ones((len(STEPS), len(seeds))),
        "actor_grad_mean": np.zeros((len(STEPS), len(seeds))),
        "actor_grad_std": np.ones((len(STEPS), len(seeds))),
        # the learned model's error shrinks along training; NaN without one (as recorded)
        "model_error": (
            np.full((len(STEPS), len(seeds)), np.nan)
            if spec.model != "learned"
            else np.linspace(1.0, 0.1, len(STEPS))[:, None].repeat(len(seeds), 1)
        ),
        "model_error_h": (
            np.full((len(STEPS), len(seeds)), np.nan)
            if spec.model != "learned"
            else np.full((len(STEPS), len(seeds)), 0.5 * (1 + spec.horizon))
        ),
    }
    if diverged_seed is not None:  # diverges in the last interval, one step after the one before
        metrics["diverged"][-1, seeds.index(diverged_seed)] = 1.0
        metrics["diverged_step"][-1, seeds.index(diverged_seed)] = STEPS[-2] + 1
    for name, fn in (extra or {}).items():
        metrics[name] = np.array([[fn(s, i) for s in seeds] for i in range(len(STEPS))], float)
    wall_s = wall(spec) if wall_s is None else wall_s
    result = TrainResult(list(seeds), metrics, compile_s=20.0, phase_s={"train": wall_s - 20})
    rows = run_rows(
        spec,
        list(seeds),
        result,
        started="2026-12-14T00:00:00+00:00",
        wall_s=wall_s,
        prov=prov or PROV,
        tags=tags or {"suite": "synthetic", "scale": "test"},
    )
    tidy = tidy_metrics(result, [r["run_id"] for r in rows])
    for row in rows:
        results.write_run(out, row, tidy[tidy.run_id == row["run_id"]])


def noise(seed: int) -> float:
    return 4.0 * (seed - 2)  # +-8 around the mean: a tight but real spread over seeds


def shuffled_noise(rng: np.random.Generator, level: float):
    """Seed -> level + `noise` with the seeds' values permuted: the same spread and IQM, but a
    group's own. The claims compute their contrasts seed by seed, so a noise every group shared
    would cancel in them and leave no spread (a world whose seeds decide everything)."""
    perm = rng.permutation(len(SEEDS))
    return lambda seed: level + noise(int(perm[seed]))


def build_world(out, holds: bool) -> None:
    """InvertedPendulum, SAC and DDPG, every method row, H in HORIZONS, particles, and the target
    analysis. holds=True: the paper's conclusions by construction; False: each one reversed."""
    env = "inverted_pendulum"
    rng = np.random.default_rng(0)  # each group's own order of the seeds' noise

    def ce(h):  # saturating (gains shrink) vs convex (gains grow)
        return 500 + 400 * (1 - math.exp(-h / 2)) if holds else 200 + 6 * h * h

    for agent in ("sac", "ddpg"):
        add_group(out, RunSpec(env=env, agent=agent), shuffled_noise(rng, ce(0)))
        if agent == "sac":  # H = 0 with 30 next-action samples in the TD target
            add_group(
                out,
                RunSpec(env=env, agent=agent, particles=30),
                shuffled_noise(rng, ce(0) + (3 if holds else 300)),
            )
        for h in HORIZONS[1:]:
            base = ce(h)
            spec = lambda **kw: RunSpec(env=env, agent=agent, horizon=h, **kw)  # noqa: E731
            # CE's model rollouts cost time (or, reversed, Retrace is the slow one).
            ce_wall, retrace_wall = (100 + 50 * h, 100 + 5 * h) if holds else (100, 100 + 50 * h)
            add_group(
                out,
                spec(expansion="critic", model="oracle"),
                shuffled_noise(rng, base),
                diverged_seed=4 if h == 5 else None,
                wall_s=ce_wall,
            )
            add_group(
                out,
                spec(expansion="critic", model="learned"),
                shuffled_noise(rng, base - (10 if holds else 200)),
                wall_s=ce_wall,
            )
            add_group(
                out,
                spec(expansion="retrace"),
                shuffled_noise(rng, base + (5 if holds else -400)),
                wall_s=retrace_wall,
            )
            ae = 800 - 20 * h if holds else 300 + 40 * h  # degrades vs improves with H
            # AE's actor-gradient spread grows with H, its critic's stays flat (or reversed).
            rank = rng.permutation(len(SEEDS))  # this H's own order of the seeds' spread
            grads = {
                "actor_grad_std": lambda s, i: (
                    math.exp((0.3 if holds else -0.3) * h) * (1 + 0.05 * rank[s])
                ),
                "critic_grad_std": lambda s, i: (
                    (1.0 if holds else math.exp(0.5 * h)) * (1 + 0.05 * rank[s])
                ),
            }
            add_group(
                out,
                spec(expansion="actor", model="oracle"),
                shuffled_noise(rng, ae),
                extra=grads,
            )
            add_group(
                out,
                spec(expansion="actor", model="learned"),
                shuffled_noise(rng, ae - (5 if holds else 200)),
                extra=grads,
            )
            if agent == "sac":
                add_group(
                    out,
                    spec(expansion="critic", model="oracle", particles=30),
                    shuffled_noise(rng, base + (3 if holds else 300)),
                )

    def var(h):  # target variance grows with H (or shrinks), mean flat (or moving)
        return 0.1 * (1 + h) if holds else 1.0 / (1 + h)

    extra = {}
    for h in HORIZONS:
        extra[f"tv_target_var_h{h}"] = lambda s, i, h=h: var(h) * (1 + 0.05 * s)
        extra[f"tv_target_mean_h{h}"] = lambda s, i, h=h: (
            (50 + 0.1 * h if holds else 50 + 10 * h) + 0.01 * s
        )
        extra[f"tv_wasserstein_h{h}"] = lambda s, i, h=h: (
            (5.0 / (1 + h) if holds else 0.5 * (1 + h)) + 0.01 * i + 0.02 * s
        )
    add_group(
        out,
        RunSpec(env=env, tv_horizons=HORIZONS, tv_particles=8, tv_samples=16, tv_mc_steps=30),
        shuffled_noise(rng, 700),
        extra=extra,
    )


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    root = tmp_path_factory.mktemp("worlds")
    build_world(root / "holds" / "store", holds=True)
    build_world(root / "reversed", holds=False)
    return {
        "holds": data.load(root / "holds"),
        "reversed": data.load(root / "reversed"),
        "root": root,
    }


def verdicts(res) -> dict[tuple[int, str], str]:
    table = claims.table(claims.all_cells(data.per_run(res), res.metrics))
    return dict(zip(zip(table.claim, table.score, strict=True), table.verdict, strict=True))


ROWS = [(i, score) for i in range(1, 7) for score in claims.SCORES.values()] + [
    (number, score) for number, score in claims.DIAGNOSTIC_CLAIMS.items()
]


def test_claims_find_the_papers_conclusions_where_they_hold(worlds):
    # The synthetic curves rise linearly to their final return, so both scores agree.
    assert verdicts(worlds["holds"]) == {row: "supported" for row in ROWS}


def test_claims_find_them_reversed_where_they_do_not(worlds):
    assert verdicts(worlds["reversed"]) == {row: "contradicted" for row in ROWS}


def test_claim_cells_hold_the_hand_worked_statistics(worlds):
    cells = claims.cells_table(
        claims.all_cells(data.per_run(worlds["holds"]), worlds["holds"].metrics)
    )
    cells = cells[cells.score.isin(["final return", claims.TARGET_SCORE])]
    one = cells[(cells.claim == 1) & cells["where"].str.contains("SAC CE learned")].iloc[0]
    # gain per step H 0->1 minus H 1->10 of 500 + 400 (1 - exp(-H/2)) (learned: -10 for H > 0;
    # the seed noise is symmetric, so the IQMs are the noiseless values).
    s0, s1, s10 = (
        500 - 0,
        500 + 400 * (1 - math.exp(-0.5)) - 10,
        500 + 400 * (1 - math.exp(-5)) - 10,
    )
    s3, s5 = (500 + 400 * (1 - math.exp(-h / 2)) - 10 for h in (3, 5))
    later = [(s3 - s1) / 2, (s5 - s3) / 2, (s10 - s5) / 5]  # the gains per step after H = 1
    assert one.estimate == pytest.approx((s1 - s0) / 1 - sum(later) / 3)
    two = cells[(cells.claim == 2) & cells["where"].str.contains("SAC CE oracle H=3")].iloc[0]
    assert two.estimate == pytest.approx(10.0) and two.verdict == "supported"
    assert "margin 90" in two.statistic  # 10% of the best IQM, 900.0
    six = cells[(cells.claim == 6) & (cells["where"] == "inverted_pendulum: SAC P=30 H=0 vs P=1")]
    assert six.iloc[0].estimate == pytest.approx(3.0)  # 30 next-action samples at H = 0: +3
    four = cells[(cells.claim == 4) & cells["where"].str.contains("SAC AE oracle")].iloc[0]
    assert four.estimate == pytest.approx((800 - 200) - (800 - 20))
    # On the AUC score: a curve rising linearly from f/4 to f has mean (f/4 + f) / 2 = 5f/8.
    auc = claims.cells_table(
        claims.all_cells(data.per_run(worlds["holds"]), worlds["holds"].metrics)
    )
    four_auc = auc[(auc.claim == 4) & (auc.score == "mean return over training")].iloc[0]
    assert four_auc.estimate == pytest.approx(5 / 8 * ((800 - 200) - (800 - 20)))


def test_a_configuration_short_of_seeds_is_left_out_of_its_claims_n_and_cells(tmp_path):
    """CE oracle and Retrace at H = 1 on five seeds, at H = 5 Retrace on one so far: claim 3
    decides on the H = 1 cell alone, its n is that cell's 5 (not the 1 of the cell left out),
    and its cells say one was left out."""
    env = "inverted_pendulum"
    rng = np.random.default_rng(0)
    add_group(tmp_path, RunSpec(env=env), shuffled_noise(rng, 500))
    for h in (1, 5):
        ce = RunSpec(env=env, expansion="critic", model="oracle", horizon=h)
        add_group(tmp_path, ce, shuffled_noise(rng, 800))
    add_group(tmp_path, RunSpec(env=env, expansion="retrace", horizon=1), shuffled_noise(rng, 790))
    retrace5 = RunSpec(env=env, expansion="retrace", horizon=5)
    add_group(tmp_path, retrace5, shuffled_noise(rng, 790), seeds=(0,))
    res = data.load(tmp_path)
    cells = claims.all_cells(data.per_run(res), res.metrics)
    three = [c for c in cells if c.claim == 3 and c.score == "final return"]
    assert sorted(c.estimate.n for c in three) == [1, 5]
    row = claims.table(cells).set_index(["claim", "score"]).loc[(3, "final return")]
    assert row.n == 5 and row.verdict == "supported"
    assert row.cells == (
        "1 support, 0 contradict on their own (Holm) of 1; 1 with fewer than 3 seeds left out"
    )


def test_particle_cells_at_h0_compare_with_the_run_the_curve_starts_from():
    plain, plain30 = ("ip", "sac", "none", "none", 1, 0), ("ip", "sac", "none", "none", 30, 0)
    ae10, ae10_h1 = ("ip", "sac", "actor", "oracle", 10, 0), ("ip", "sac", "actor", "oracle", 10, 1)
    ae_h1 = ("ip", "sac", "actor", "oracle", 1, 1)
    lone = ("ip", "sac", "actor", "learned", 10, 3)  # no P = 1 run at H = 3: no cell
    scores = {k: np.ones(3) for k in (plain, plain30, ae10, ae10_h1, ae_h1, lone)}
    assert sorted(claims.particle_pairs(scores)) == sorted(
        [
            (plain30, plain, "ip: SAC P=30 H=0 vs P=1"),
            (ae10, plain, "ip: SAC AE oracle P=10 H=0 vs P=1"),  # AE keeps no P = 1 run at H = 0
            (ae10_h1, ae_h1, "ip: SAC AE oracle P=10 H=1 vs P=1"),
        ]
    )


def test_not_enough_data_is_said_not_guessed(tmp_path):
    add_group(tmp_path, RunSpec(env="inverted_pendulum"), lambda s: 900 + noise(s))
    res = data.load(tmp_path)
    assert set(verdicts(res).values()) == {"not enough data"}


def test_statistics_against_hand_worked_numbers():
    assert stats.iqm(np.array([1.0, 2, 3, 4, 100])) == 3.0  # trims one of five each side
    assert stats.iqm(np.array([1.0, 2, 4])) == pytest.approx(7 / 3)  # < 4 values: the mean
    est = stats.iqm_ci(np.array([10.0, 10.0, 10.0]))
    assert (est.value, est.lo, est.hi) == (10.0, 10.0, 10.0)
    assert not stats.iqm_ci(np.array([5.0])).has_interval
    d = stats.iqm_difference(np.array([10.0, 11, 12]), np.array([1.0, 2, 3]))
    assert d.value == 9.0 and 7.0 <= d.lo < 9.0 < d.hi <= 11.0
    assert stats.area_under_curve(np.array([0, 10, 20]), np.array([0.0, 10, 10])) == 7.5


def test_settings_come_in_the_papers_order_of_environments():
    labels = [
        "halfcheetah",
        "cartpole_swingup",
        "inverted_pendulum (discount=0.9)",
        "point_mass",
        "inverted_pendulum",
        "hopper (steps=1000)",
    ]
    assert data.in_paper_order(labels) == [
        "inverted_pendulum",
        "inverted_pendulum (discount=0.9)",
        "cartpole_swingup",
        "hopper (steps=1000)",
        "halfcheetah",
        "point_mass",
    ]


def test_learning_curves_have_a_panel_per_method_and_a_line_per_horizon(worlds):
    curves = data.metric_frame(worlds["holds"], "eval_return")
    fig = figures.learning_curves(curves, "sac")
    titles = [ax.get_title().split("\n")[0] for ax in fig.axes]
    assert titles == [
        "SAC CE oracle",
        "SAC CE learned",
        "SAC Retrace",
        "SAC AE oracle",
        "SAC AE learned",
    ]
    labels = [line.get_label() for line in fig.axes[0].lines]
    assert [lab for lab in labels if "(n=" in lab] == [
        "H=0 (n=5)",
        "H=1 (n=5)",
        "H=3 (n=5)",
        "H=5 (n=4)",
        "H=10 (n=5)",
    ]
    assert "H=5 diverged" in labels  # the diverged run, drawn on its own
    particles = figures.learning_curves(curves, "sac", many_particles=True)
    assert [ax.get_title().split("\n")[0] for ax in particles.axes] == ["SAC CE oracle P=30"]
    assert figures.learning_curves(curves, "ddpg", many_particles=True) is None


def test_every_figure_of_a_full_report_is_drawn(worlds, tmp_path):
    rep = write.build(worlds["holds"], "holds")
    assert list(rep.figures)[:2] == ["horizon_sac", "learning_curves_sac"]  # the main figure first
    assert set(rep.figures) == {
        "learning_curves_sac",
        "learning_curves_sac_particles",
        "learning_curves_ddpg",
        "horizon_sac",
        "horizon_ddpg",
        "oracle_vs_learned",
        "gradients_sac_inverted_pendulum",
        "gradients_ddpg_inverted_pendulum",
        "target_variance",
        "model_error",
        "divergence",
    }
    assert rep.missing == [
        "discount_ablation: no setting run at two or more discounts (suite discount-ablation)",
        "model_schedule_ablation: no setting run on two or more model schedules (suite "
        "model-schedule)",
        "coverage of synthetic/test: plan unknown (no suite 'synthetic' in the repository or on "
        "disk)",
    ]
    assert "coverage" not in rep.tables
    horizon = rep.figures["horizon_sac"][0]
    assert len(horizon.axes) == 2  # final return, AUC
    legend = [t.get_text() for t in horizon.axes[0].get_legend().get_texts()]
    assert legend == [
        "CE oracle",
        "CE learned",
        "Retrace",
        "AE oracle",
        "AE learned",
        "CE oracle P=30",
    ]
    tv = rep.figures["target_variance"][0]
    assert [ax.get_title().split("\n")[0] for ax in tv.axes] == [
        "evaluation return",
        "Wasserstein distance",
        "target mean",
        "target variance",
    ]
    assert [ln.get_label() for ln in tv.axes[3].lines] == [f"H={h} (n=5)" for h in HORIZONS]
    errors = rep.figures["model_error"][0]
    assert len(errors.axes) == 2 * 4  # 2 errors x (SAC, DDPG) x (CE, AE) learned
    assert [ln.get_label() for ln in errors.axes[0].lines] == [f"H={h} (n=5)" for h in HORIZONS[1:]]
    page = write.write(rep, tmp_path / "report")
    files = {p.name for p in (tmp_path / "report").iterdir()}
    assert {f"{name}.png" for name in rep.figures} <= files
    assert {
        "claims.csv",
        "summary.csv",
        "time_table.csv",
        "provenance.csv",
        "report.md",
        "index.html",
    } <= files
    html = page.read_text()
    assert html.count("data:image/png;base64,") == len(rep.figures) and "abc123" in html


def test_model_error_figure_says_why_an_h0_column_has_no_h_step_error(tmp_path):
    """CE learned at H = 1 and 5, and AE learned with 10 particles at H = 0 only (no rollout, so
    its H-step error is NaN, as recorded): CE's panels draw a line per H; AE's H-step panel
    says that only H = 0 ran, not 'no runs'."""
    env = "inverted_pendulum"
    for h in (1, 5):
        add_group(tmp_path, RunSpec(env=env, expansion="critic", model="learned", horizon=h), noise)
    ae0 = RunSpec(env=env, expansion="actor", model="learned", horizon=0, particles=10)
    add_group(tmp_path, ae0, noise, extra={"model_error_h": lambda s, i: np.nan})
    res = data.load(tmp_path)
    frames = {m: data.metric_frame(res, m) for m in ("model_error", "model_error_h")}
    fig = figures.model_errors(frames)
    titles = [" ".join(ax.get_title().split("\n")) for ax in fig.axes]
    assert titles == [f"SAC AE learned P=10 {env}", f"SAC CE learned {env}"] * 2
    one_step_ae, one_step_ce, h_step_ae, h_step_ce = fig.axes
    assert [line.get_label().split()[0] for line in h_step_ce.lines] == ["H=1", "H=5"]
    assert len(one_step_ae.lines) == 1 and len(one_step_ce.lines) == 2
    assert not h_step_ae.lines
    assert [t.get_text() for t in h_step_ae.texts] == ["only H = 0 so far: no rollout"]


def test_model_schedule_ablation_figure(tmp_path):
    # The main grid on the cpu schedule (more runs), the model-schedule suite's paper-schedule
    # setting beside it: plain SAC and CE oracle / learned at H = 5.
    ip = RunSpec(env="inverted_pendulum")
    for schedule in ("cpu", "paper"):
        at = dataclasses.replace(ip, model_schedule=schedule)
        add_group(tmp_path, at, lambda s: 500 + noise(s))
        for model, score in (("oracle", 600), ("learned", 540 if schedule == "cpu" else 590)):
            spec = dataclasses.replace(at, expansion="critic", model=model, horizon=5)
            add_group(tmp_path, spec, lambda s, v=score: v + noise(s))
    cpu = dataclasses.replace(ip, model_schedule="cpu", expansion="retrace", horizon=5)
    add_group(tmp_path, cpu, lambda s: 550 + noise(s))
    per_run = data.per_run(data.load(tmp_path))
    fig = figures.ablation(per_run, "model_schedule")
    assert [ax.get_title().split("\n")[0] for ax in fig.axes] == ["SAC CE oracle", "SAC CE learned"]
    legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert legend == ["model_schedule=cpu", "model_schedule=paper"]
    # CE learned at H = 5: 540 on the cpu schedule, 590 on the paper's.
    lines = {c.get_label(): c.lines[0].get_ydata() for c in fig.axes[1].containers}
    assert list(lines["model_schedule=paper"]) == pytest.approx([500, 590])
    assert list(lines["model_schedule=cpu"]) == pytest.approx([500, 540])
    # The horizon figure leaves the paper-schedule setting to the ablation figure.
    horizon = figures.horizon_summary(per_run, "sac")
    assert [ax.get_title() for ax in horizon.axes] == ["inverted_pendulum"] * 2
    title = " ".join(horizon.texts[0].get_text().split())
    assert "other model schedules (1): see the model-schedule-ablation figure" in title
    assert figures.ablation(per_run, "discount") is None


def test_discount_ablation_figure(tmp_path):
    for d in (0.9, 0.99):
        add_group(tmp_path, RunSpec(env="inverted_pendulum", discount=d), lambda s: 500 + noise(s))
        add_group(
            tmp_path,
            RunSpec(
                env="inverted_pendulum", discount=d, expansion="critic", model="oracle", horizon=5
            ),
            lambda s: 600 + noise(s),
        )
    # a method run at one discount only (the main grid's) gets no panel of its own
    add_group(
        tmp_path,
        RunSpec(env="inverted_pendulum", discount=0.9, expansion="retrace", horizon=5),
        lambda s: 550 + noise(s),
    )
    fig = figures.ablation(data.per_run(data.load(tmp_path)), "discount")
    assert len(fig.axes) == 1
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        "discount=0.9",
        "discount=0.99",
    ]
    # The horizon figure leaves the discount-0.99 setting (all its methods are in the figure
    # above) to the ablation: one column, the main setting's (discount 0.9, the most runs).
    fig = figures.horizon_summary(data.per_run(data.load(tmp_path)), "sac")
    assert [ax.get_title() for ax in fig.axes] == ["inverted_pendulum"] * 2
    assert "other discounts (1): see the discount-ablation figure" in " ".join(
        fig.texts[0].get_text().split()
    )
    # Learning curves: Retrace was not run at H > 0 at discount 0.99; its panel there says so
    # instead of repeating the plain H = 0 curve.
    curves = figures.learning_curves(data.metric_frame(data.load(tmp_path), "eval_return"), "sac")
    retrace_099 = curves.axes[3]  # rows CE oracle, Retrace; columns discount 0.9, 0.99
    assert not retrace_099.axison and not retrace_099.lines
    assert "not run at H > 0" in retrace_099.texts[0].get_text()
    assert curves.axes[2].get_title().startswith("SAC Retrace") and curves.axes[2].lines
    # A method run at discount 0.99 only is drawn nowhere else: the setting keeps its column.
    ae = RunSpec(env="inverted_pendulum", discount=0.99, expansion="actor", model="oracle")
    add_group(tmp_path, dataclasses.replace(ae, horizon=5), lambda s: 300 + noise(s))
    fig = figures.horizon_summary(data.per_run(data.load(tmp_path)), "sac")
    assert len(fig.axes) == 4 and "other discounts" not in fig.texts[0].get_text()


def test_a_configuration_short_of_its_studys_seeds_is_drawn_hollow(tmp_path):
    """CE oracle at H = 1 and 5 on all five seeds, H = 10 on two so far: in the horizon
    figure H = 10's points (final return and mean over training) are hollow, the others
    filled, and the title says what hollow means."""
    env = "inverted_pendulum"
    add_group(tmp_path, RunSpec(env=env), lambda s: 500 + noise(s))
    for h, seeds in ((1, SEEDS), (5, SEEDS), (10, (0, 1))):
        spec = RunSpec(env=env, expansion="critic", model="oracle", horizon=h)
        add_group(tmp_path, spec, lambda s: 600 + noise(s), seeds=seeds)
    fig = figures.horizon_summary(data.per_run(data.load(tmp_path)), "sac")
    for ax in fig.axes:
        hollow = [
            line for line in ax.lines if line.get_markerfacecolor() in ("white", (1, 1, 1, 1))
        ]
        assert len(hollow) == 1 and list(hollow[0].get_xdata()) == [10]
    assert "hollow: fewer seeds so far" in " ".join(fig.texts[0].get_text().split())
    # All on their study's seeds: nothing hollow, no note.
    full = tmp_path / "full"
    add_group(full, RunSpec(env=env), lambda s: 500 + noise(s))
    add_group(full, RunSpec(env=env, expansion="critic", model="oracle", horizon=1), lambda s: 6)
    fig = figures.horizon_summary(data.per_run(data.load(full)), "sac")
    assert all(line.get_markerfacecolor() != "white" for ax in fig.axes for line in ax.lines)
    assert "hollow" not in fig.texts[0].get_text()


def test_a_line_is_dotted_across_horizons_it_was_not_run_at(tmp_path):
    """CE oracle at H = 1, 5 and 10, AE oracle at H = 10 only so far: AE's join from H = 0 to
    H = 10 passes horizons the panel has (1, 5) that AE has not been run at, so it is dotted and
    the title says why; CE's joins are solid. Once AE has H = 1 and 5 too, nothing is dotted."""
    env = "inverted_pendulum"
    add_group(tmp_path, RunSpec(env=env), lambda s: 500 + noise(s))
    for h in (1, 5, 10):
        spec = RunSpec(env=env, expansion="critic", model="oracle", horizon=h)
        add_group(tmp_path, spec, lambda s: 600 + noise(s))
    ae = RunSpec(env=env, expansion="actor", model="oracle", horizon=10)
    add_group(tmp_path, ae, lambda s: 700 + noise(s))

    def joins(fig):
        """(x data, line style) of every join of the top-left panel (lines without markers)."""
        ax = fig.axes[0]
        return sorted(
            (tuple(line.get_xdata()), line.get_linestyle())
            for line in ax.lines
            if line.get_marker() in ("None", "", None) and len(line.get_xdata()) == 2
        )

    fig = figures.horizon_summary(data.per_run(data.load(tmp_path)), "sac")
    # Two lines with H = 0 shared: CE 0-1, 1-5, 5-10 solid; AE 0-10 dotted.
    assert joins(fig) == [((0, 1), "-"), ((0, 10), ":"), ((1, 5), "-"), ((5, 10), "-")]
    assert "dotted: across horizons not run yet" in " ".join(fig.texts[0].get_text().split())
    for h in (1, 5):
        add_group(tmp_path, dataclasses.replace(ae, horizon=h), lambda s: 700 + noise(s))
    fig = figures.horizon_summary(data.per_run(data.load(tmp_path)), "sac")
    assert all(style == "-" for _, style in joins(fig)) and len(joins(fig)) == 6
    assert "dotted" not in fig.texts[0].get_text()


def test_time_table_shows_the_measured_times_and_ratios(worlds):
    table = timetable.with_paper(timetable.measured(data.per_run(worlds["holds"])))
    row = table[(table.method == "SAC-CE (oracle)") & (table.horizon == 5)].iloc[0]
    assert row.seconds == 330.0 and row.ratio_h0 == pytest.approx(330 / 80)  # compile excluded
    assert (row.paper_minutes, row.paper_ratio_h0) == (12.0, 2.0)
    h0 = table[(table.method == "SAC-AE (oracle)") & (table.horizon == 0)].iloc[0]
    assert (h0.seconds, h0.ratio_h0, h0.paper_minutes) == (80.0, 1.0, 6.0)
    assert math.isnan(table[(table.method == "SAC-CE (learned)")].paper_minutes.iloc[0])
    text = timetable.markdown(table, compare_paper=True)
    assert (
        "| inverted_pendulum | SAC-CE (oracle) | 1m20s (x1.0) / paper 6m00s (x1.0) | "
        "2m10s (x1.6) / paper 8m00s (x1.3) |" in text
    )
    assert timetable.human(42) == "42s" and timetable.human(3 * 3600 + 20 * 60) == "3h20m"


def write_timings(
    root,
    seconds: dict,
    host_load: float = 3.0,
    name: str = "t",
    estimator: int | None = None,
    seeds=SEEDS,
) -> None:
    """A `vebench time` file `name` under `root`: one row per spec with its estimated seconds
    of a program of `seeds` (and the estimator's version, where given: a file without the
    column is version 1)."""
    rows = []
    for spec, train_s in seconds.items():
        spec = spec.resolve()
        rows.append(
            {
                "config_id": timing.config_id(spec),
                "spec_json": json.dumps(spec.to_dict(), sort_keys=True),
                "label": spec.method,
                "program_seeds": ",".join(map(str, seeds)),
                "train_s": train_s,
                "host_load": host_load,
                "host_cores": 2,
                "measured_at": "2026-12-16T18:00:00Z",
                **PROV,
                **({} if estimator is None else {"estimator": estimator}),
            }
        )
    (root / "timings").mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(root / "timings" / f"{name}.csv", index=False)


def test_controlled_timings_make_their_time_table_and_decide_claim_10(worlds, tmp_path):
    """The walls of the world where the paper holds make Retrace faster at H = 5 (CE 350 s,
    Retrace 125 s); timings measured by `vebench time` say CE oracle 25 s, Retrace 50 s, SAC
    100 s: claim 10's CE-oracle cell is taken from them (0.5x, contradicted), the CE-learned
    cell, not timed, from the walls."""
    env = "inverted_pendulum"
    ce5 = RunSpec(env=env, expansion="critic", model="oracle", horizon=5)
    write_timings(
        tmp_path,
        {
            RunSpec(env=env): 100.0,
            ce5: 25.0,
            RunSpec(env=env, expansion="retrace", horizon=5): 50.0,
        },
    )
    res = worlds["holds"]
    timings = data.timed_configurations(tmp_path, res.runs)
    assert list(timings.setting) == [env] * 3  # the label the runs of that setting have
    table = timetable.timed(timings).set_index(["method", "horizon"])
    assert table.loc[("SAC-CE (oracle)", 5), "seconds"] == 25.0
    assert table.loc[("SAC-CE (oracle)", 5), "ratio_h0"] == 0.25
    assert table.loc[("SAC-Retrace", 5), "host_load"] == 3.0
    cells = {c.where: c for c in claims.timing_cells(data.per_run(res), timings)}
    oracle = cells[f"{env}: SAC CE oracle vs Retrace H=5 on cpu:cpu"]
    assert oracle.estimate.value == 0.5 and oracle.verdict == "contradicted"
    assert "timed by `vebench time`" in oracle.note
    # Not timed: the learned-model cell keeps the walls (and so, the other settings).
    learned = cells[f"{env}: SAC CE learned vs Retrace H=5 on cpu:cpu"]
    assert learned.estimate.value == pytest.approx(330 / 105) and "full-run walls" in learned.note
    assert "timed by" not in cells[f"{env}: DDPG CE oracle vs Retrace H=5 on cpu:cpu"].note
    # The claim's row counts its timings by side (the timed CE oracle against the three from
    # the walls); they have no test to count by Holm.
    (row,) = claims.table(list(cells.values())).query("claim == 10").to_dict("records")
    assert row["cells"] == "3 support, 1 contradict of 4 (one timing each: no test)"
    assert row["verdict"] == "mixed"
    # The check: each timed configuration beside its wall, plain SAC's H = 0 cell once.
    walls = timetable.measured(data.per_run(res))
    check = timetable.timing_check(timetable.timed(timings), walls)
    assert check[["method", "horizon", "timed_s", "wall_s"]].values.tolist() == [
        ["SAC", 0, 100.0, 80.0],
        ["SAC-CE (oracle)", 5, 25.0, 330.0],
        ["SAC-Retrace", 5, 50.0, 105.0],
    ]
    assert check.wall_over_timed.tolist() == pytest.approx([0.8, 13.2, 2.1])
    # A timing of programs of another seed count is not checked against these walls.
    write_timings(tmp_path / "three", {RunSpec(env=env): 60.0}, seeds=(0, 1, 2))
    three = data.timed_configurations(tmp_path / "three", res.runs)
    assert timetable.timing_check(timetable.timed(three), walls).empty
    rep = write.build(dataclasses.replace(res, timings=timings), "store")
    assert "time_table_timed" in rep.tables and "vebench time" in rep.tables["time_table_timed"][1]
    assert len(rep.tables["timing_check"][0]) == 3


def test_timed_ratios_are_taken_within_a_measurement(worlds, tmp_path):
    """Measurement a, at load 3: SAC 100 s, CE oracle H=5 25 s, Retrace H=5 50 s; measurement b,
    on a busier host (load 6): SAC 200 s, CE oracle 100 s, no Retrace; e, at load 1: CE oracle
    40 s alone. CE oracle's cell is a's, the quietest measurement with a ratio: seconds 25, ratio
    0.25 (not a median of loads' seconds, nor 40 / 100 across measurements); claim 10 from a."""
    env = "inverted_pendulum"
    sac, ce5 = RunSpec(env=env), RunSpec(env=env, expansion="critic", model="oracle", horizon=5)
    retrace5 = RunSpec(env=env, expansion="retrace", horizon=5)
    write_timings(tmp_path, {sac: 100.0, ce5: 25.0, retrace5: 50.0}, name="a")
    write_timings(tmp_path, {sac: 200.0, ce5: 100.0}, host_load=6.0, name="b")
    write_timings(tmp_path, {ce5: 40.0}, host_load=1.0, name="e")
    # Rows without a readable spec (a damaged or foreign file) are left out, not fatal.
    (tmp_path / "timings" / "c.csv").write_text("spec_json,train_s\nnot json,3\n,4\n")
    (tmp_path / "timings" / "d.csv").write_text("label,train_s\nsac,5\n")
    timings = data.timed_configurations(tmp_path, worlds["holds"].runs)
    assert len(timings) == 6
    cell = timetable.timed(timings).set_index(["method", "horizon"]).loc[("SAC-CE (oracle)", 5)]
    assert (cell.seconds, cell.ratio_h0, cell.programs) == (25.0, 0.25, 3)
    assert cell.host_load == 3.0
    cells = {c.where: c for c in claims.timing_cells(pd.DataFrame(), timings)}
    (oracle,) = cells.values()
    assert oracle.estimate.value == 0.5 and oracle.estimate.n == 1


def test_the_newest_estimator_is_taken_before_a_quieter_older_one(worlds, tmp_path):
    """Measurement a (estimator 1, no column), at load 1: SAC 100 s, CE oracle H=5 25 s,
    Retrace 50 s; b (estimator 2), at load 4: SAC 120 s, CE oracle 36 s, Retrace 24 s. The
    table's CE cell is b's (36 s, x0.3), the coverage's seconds are b's, and claim 10 takes
    b's ratio alone (1.5x, supported), not the median with a's 0.5x."""
    env = "inverted_pendulum"
    sac, ce5 = RunSpec(env=env), RunSpec(env=env, expansion="critic", model="oracle", horizon=5)
    retrace5 = RunSpec(env=env, expansion="retrace", horizon=5)
    write_timings(tmp_path, {sac: 100.0, ce5: 25.0, retrace5: 50.0}, host_load=1.0, name="a")
    write_timings(
        tmp_path, {sac: 120.0, ce5: 36.0, retrace5: 24.0}, host_load=4.0, name="b", estimator=2
    )
    timings = data.timed_configurations(tmp_path, worlds["holds"].runs)
    assert sorted(timings.estimator.tolist()) == [1, 1, 1, 2, 2, 2]
    cell = timetable.timed(timings).set_index(["method", "horizon"]).loc[("SAC-CE (oracle)", 5)]
    assert (cell.seconds, cell.ratio_h0, cell.host_load) == (36.0, 0.3, 4.0)
    seconds = coverage.timed_seconds(timings)
    assert seconds[(timing.config_id(ce5.resolve()), len(SEEDS))] == 36.0
    (oracle,) = claims.timing_cells(pd.DataFrame(), timings)
    assert oracle.estimate.value == 1.5 and oracle.estimate.n == 1
    assert oracle.verdict == "supported"


def test_a_particles_row_without_its_plain_agent_is_timed_against_its_own_h0(worlds, tmp_path):
    """AE with P = 10 stays AE at H = 0, and no plain SAC ran with 10 particles: its row's ratios
    are to its own H = 0 cell (120 s at H = 0, 360 s at H = 5: x1.0, x3.0), while a P = 1 row
    keeps plain SAC's (CE oracle 75 s over SAC's 50 s: x1.5)."""
    env = "inverted_pendulum"
    ae = {"env": env, "expansion": "actor", "model": "oracle", "particles": 10}
    write_timings(
        tmp_path,
        {
            RunSpec(env=env): 50.0,
            RunSpec(env=env, expansion="critic", model="oracle", horizon=5): 75.0,
            RunSpec(**ae, horizon=0): 120.0,
            RunSpec(**ae, horizon=5): 360.0,
        },
    )
    timings = data.timed_configurations(tmp_path, worlds["holds"].runs)
    table = timetable.timed(timings).set_index(["method", "horizon"]).ratio_h0
    assert table[("SAC-AE (oracle) P=10", 0)] == 1.0
    assert table[("SAC-AE (oracle) P=10", 5)] == 3.0
    assert table[("SAC-CE (oracle)", 5)] == 1.5


def test_time_table_says_how_loaded_and_how_fast_the_host_was(tmp_path):
    """Plain SAC trained at load 1.0 throughout, CE H = 5 at 2, 3, 4, 5 over its four intervals
    (mean 3.5), on 2 cores: the cells carry those loads, the SAC-CE row their range. The host's
    speed (the same for every seed of a program): 40 GFLOP/s under SAC, 10, 10, 14, 14 under CE
    (mean 12)."""
    store, prov = tmp_path / "store", {**PROV, "host_cores": 2}
    env = "inverted_pendulum"
    add_group(
        store,
        RunSpec(env=env),
        lambda s: 100.0,
        extra={"host_load": lambda s, i: 1.0, "host_gflops": lambda s, i: 40.0},
        seeds=(0, 1),
        prov=prov,
    )
    ce = RunSpec(env=env, expansion="critic", model="oracle", horizon=5)
    add_group(
        store,
        ce,
        lambda s: 200.0,
        extra={
            "host_load": lambda s, i: 2.0 + i,
            "host_gflops": lambda s, i: 10.0 if i < 2 else 14.0,
        },
        seeds=(0, 1),
        prov=prov,
    )
    add_group(
        store, RunSpec(env=env, expansion="retrace", horizon=5), lambda s: 150.0, seeds=(0, 1)
    )  # an older run: no load, no cores recorded
    per_run = data.per_run(data.load(store))
    table = timetable.measured(per_run)
    cells = table.set_index(["method", "horizon"])
    assert cells.loc[("SAC-CE (oracle)", 5), "host_load"] == pytest.approx(3.5)
    assert cells.loc[("SAC-CE (oracle)", 0), "host_load"] == pytest.approx(1.0)
    assert cells.loc[("SAC-CE (oracle)", 5), "host_cores"] == 2
    assert math.isnan(cells.loc[("SAC-Retrace", 5), "host_load"])
    assert cells.loc[("SAC-CE (oracle)", 5), "host_gflops"] == pytest.approx(12.0)
    assert cells.loc[("SAC-CE (oracle)", 0), "host_gflops"] == pytest.approx(40.0)
    assert math.isnan(cells.loc[("SAC-Retrace", 5), "host_gflops"])
    wide = timetable.wide(table, compare_paper=False).set_index("method")
    assert wide.loc["SAC-CE (oracle)", "host load"] == "1.0-3.5 of 2 cores"
    assert wide.loc["SAC-Retrace", "host load"] == "1.0 of 2 cores"  # its H = 0: plain SAC's
    assert wide.loc["SAC-CE (oracle)", "host speed"] == "12-40 GFLOP/s"
    assert wide.loc["SAC-Retrace", "host speed"] == "40 GFLOP/s"
    assert "host speed" in timetable.markdown(table, compare_paper=False)


def test_time_table_says_how_many_cores_each_program_could_use(tmp_path):
    """Plain SAC on both cores, CE H = 5 pinned to one, Retrace H = 5 from before the cores were
    recorded (each group one program of seeds 0, 1): the cells carry their cores, the rows the
    range over their cells (the plain H = 0 cell is in both)."""
    store, env = tmp_path / "store", "inverted_pendulum"
    for spec, cores in (
        (RunSpec(env=env), 2),
        (RunSpec(env=env, expansion="critic", model="oracle", horizon=5), 1),
    ):
        prov = {**PROV, "host_cores": 2, "process_cores": cores}
        add_group(store, spec, lambda s: 100.0, seeds=(0, 1), prov=prov)
    add_group(
        store, RunSpec(env=env, expansion="retrace", horizon=5), lambda s: 150.0, seeds=(0, 1)
    )
    table = timetable.measured(data.per_run(data.load(store)))
    cells = table.set_index(["method", "horizon"])
    assert cells.loc[("SAC-CE (oracle)", 5), "process_cores_max"] == 1
    assert cells.loc[("SAC-CE (oracle)", 0), "process_cores_min"] == 2
    assert cells.loc[("SAC-Retrace", 5), "process_cores_unrecorded"] == 1
    wide = timetable.wide(table, compare_paper=False).set_index("method")
    assert wide.loc["SAC-CE (oracle)", "cores/process"] == "1-2"
    assert wide.loc["SAC-Retrace", "cores/process"] == "2 (1 program unrecorded)"
    unrecorded = table[table.method == "SAC-Retrace"].assign(
        process_cores_min=np.nan, process_cores_max=np.nan, process_cores_unrecorded=2
    )
    assert timetable.wide(unrecorded, compare_paper=False)["cores/process"].item() == "unrecorded"
    assert "cores/process" in timetable.markdown(table, compare_paper=False)


def test_time_table_ranges_print_one_number_where_both_ends_print_the_same():
    row = dict(setting="inverted_pendulum", method="SAC-Retrace", seeds_per_program=3)
    row.update(seconds=60.0, ratio_h0=1.0, device="cpu:cpu", host_cores=2)
    table = pd.DataFrame(
        [
            {**row, "horizon": 0, "host_load": 5.41, "host_gflops": 39.6},
            {**row, "horizon": 5, "host_load": 5.44, "host_gflops": 40.4},
            {**row, "horizon": 10, "method": "SAC-CE (oracle)", "host_load": 5.44},
            {**row, "horizon": 0, "method": "SAC-CE (oracle)", "host_load": 5.46},
        ]
    )
    wide = timetable.wide(table, compare_paper=False).set_index("method")
    assert wide.loc["SAC-Retrace", "host load"] == "5.4 of 2 cores"
    assert wide.loc["SAC-Retrace", "host speed"] == "40 GFLOP/s"
    assert wide.loc["SAC-CE (oracle)", "host load"] == "5.4-5.5 of 2 cores"
    assert wide.loc["SAC-CE (oracle)", "host speed"] == ""


def test_report_cli_and_time_table_cli(worlds, tmp_path):
    out = tmp_path / "rep"
    result = CliRunner().invoke(app, ["report", str(worlds["root"] / "holds"), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert f"report: {out / 'index.html'}" in result.output
    assert "claim 1 (final return): supported" in result.output
    assert "claim 1 (mean return over training): supported" in result.output
    csv = tmp_path / "t.csv"
    result = CliRunner().invoke(
        app, ["time-table", str(worlds["root"] / "holds"), "--compare-paper", "--csv", str(csv)]
    )
    assert result.exit_code == 0, result.output
    assert "paper 12m00s (x2.0)" in result.output
    assert pd.read_csv(csv).seconds.max() == 580.0  # CE at H = 10: 100 + 50 x 10 - 20


@pytest.mark.parametrize("command", ["report", "time-table"])
def test_bad_results_dir_exits_2_and_writes_nothing(tmp_path, command):
    out = tmp_path / "out"
    extra = ["--out", str(out)] if command == "report" else ["--csv", str(out / "t.csv")]
    result = CliRunner().invoke(app, [command, str(tmp_path / "nope"), *extra])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "does not exist; allowed: a directory" in lines[0]
    assert not out.exists()


def test_report_of_an_empty_or_partial_dir_says_what_is_missing(tmp_path):
    (tmp_path / "empty").mkdir()
    result = CliRunner().invoke(
        app, ["report", str(tmp_path / "empty"), "--out", str(tmp_path / "r1")]
    )
    assert result.exit_code == 0, result.output
    assert "holds no runs" in result.output and (tmp_path / "r1" / "index.html").is_file()
    add_group(tmp_path / "partial", RunSpec(env="inverted_pendulum"), lambda s: 900 + noise(s))
    rep = write.build(data.load(tmp_path / "partial"), "partial")
    assert any(m.startswith("oracle_vs_learned:") for m in rep.missing)
    assert any(m.startswith("target_variance:") for m in rep.missing)
    assert "learning_curves_sac" not in rep.figures  # nothing beyond H = 0 to draw
    write.write(rep, tmp_path / "r2")
    assert "Missing" in (tmp_path / "r2" / "report.md").read_text()


COVERAGE_SUITE = """
description = "point mass: plain SAC and Retrace at H = 1, 2"
seeds = 2
[fixed]
env = "point_mass"
[grid]
horizon = [0, 1, 2]
[[methods]]
expansion = "retrace"
[scales.smoke]
"""


def cover_plan(tmp_path, text: str = COVERAGE_SUITE):
    """A variant `text` of COVERAGE_SUITE written to tmp_path: (its smoke scale, the scale's seed
    groups by label without the environment, the run rows' tags naming the suite's file)."""
    from vebench import suite as suites

    path = tmp_path / "cover.toml"
    path.write_text(text)
    plan = suites.load(str(path)).scale("smoke")
    by_label = {g.label.split(" on ")[0]: g for g in plan.groups}
    return plan, by_label, {"suite": "cover", "scale": "smoke", "suite_source": str(path)}


def test_coverage_counts_the_plans_recorded_runs_and_names_the_groups_still_to_run(tmp_path):
    from vebench import suite as suites

    path = tmp_path / "cover.toml"
    path.write_text(COVERAGE_SUITE)
    plan = suites.load(str(path)).scale("smoke")
    assert [g.label for g in plan.groups] == [
        "sac H=0 P=1 on point_mass",
        "sac-retrace H=1 P=1 on point_mass",
        "sac-retrace H=2 P=1 on point_mass",
    ]
    tags = {"suite": "cover", "scale": "smoke", "suite_source": str(path)}
    store = tmp_path / "store"
    add_group(store, plan.groups[0].spec, lambda s: 10.0, seeds=(0, 1), tags=tags)
    # one of H=1's two seeds, and it diverged: a result, so recorded; its group is not done
    add_group(store, plan.groups[1].spec, lambda s: 5.0, diverged_seed=0, seeds=(0,), tags=tags)
    res = data.load(store)
    assert sorted(res.runs.status) == ["complete", "complete", "diverged"]
    table, notes = coverage.coverage(res.runs)
    assert notes == []
    records = table.to_dict("records")
    # H=1's seed left is estimated at its recorded seed's one-seed program (110 s, 0.0 h);
    # no Retrace group is recorded whole: no line, so H=2 is unestimated
    assert records[0].pop("est_hours") == 0.0
    assert records == [
        {
            "suite": "cover",
            "scale": "smoke",
            "env": "point_mass",
            "groups": 3,
            "groups_done": 1,
            "runs": 6,
            "runs_done": 3,
            "hours_done": 0.1,  # plain SAC's group (100 s) and H=1's recorded seed (110 s)
            "still_to_run": "sac-retrace H=1 P=1 (seed 1 left); sac-retrace H=2 P=1",
            "timed": 0,
            "unestimated": 1,
        }
    ]
    rep = write.build(res, "store")
    write.write(rep, tmp_path / "report")
    md = (tmp_path / "report" / "report.md").read_text()
    assert md.index("## coverage") < md.index("## summary")
    assert (
        "| cover | smoke | point_mass | 3 | 1 | 6 | 3 | 0.1 | sac-retrace H=1 P=1 (seed 1 left); "
        "sac-retrace H=2 P=1 | 0 | 0 | 1 |" in md
    )
    path.unlink()  # a suite no longer on disk: its plan is unknown, and the report says so
    table, notes = coverage.coverage(res.runs)
    assert table.empty and notes == [
        "coverage of cover/smoke: plan unknown (no suite 'cover' in the repository or on disk)"
    ]


def test_coverage_counts_a_packaged_suite_made_of_another_suites_runs():
    """model-accuracy's runs are diminishing-horizon's (same ids) and their rows name
    diminishing-horizon: its coverage comes from the runs they share; a suite sharing none is
    not listed."""
    from vebench import suite as suites

    dh = suites.load("diminishing-horizon").scale("cpu")
    ce = [g for g in dh.groups if g.label == "sac-ce-oracle H=1 P=1 on inverted_pendulum"]
    ids = [r for g in ce for r in g.run_ids()]
    assert len(ids) == 3
    runs = pd.DataFrame(
        {
            "run_id": ids,
            "status": "complete",
            "suite": "diminishing-horizon",
            "scale": "cpu",
            "suite_source": None,
            "wall_s": 300.0,
            "compile_s": 10.0,
            "resumed_from_interval": 0,
            "started_at": "2026-12-14T00:00:00+00:00",
            "program_seeds": "0,1,2",
        }
    )
    table, notes = coverage.coverage(runs)
    assert notes == []
    by = table.set_index(["suite", "env"])
    # discount-ablation's discount-0.95 setting is diminishing-horizon's too; ddpg-determinism,
    # particles and target-variance share no run with it
    assert set(by.index.get_level_values("suite")) == {
        "diminishing-horizon",
        "discount-ablation",
        "model-accuracy",
    }
    shared = by.loc[("model-accuracy", "inverted_pendulum")]
    # model-accuracy at cpu on InvertedPendulum: 4 methods x 6 horizons of 3 seeds
    assert (shared.groups, shared.groups_done, shared.runs, shared.runs_done) == (24, 1, 72, 3)
    assert "sac-ce-oracle H=3,5,10,20,30 P=1" in shared.still_to_run


def test_coverage_estimates_the_hours_still_to_run_by_a_line_in_h(tmp_path):
    """Retrace's group at H = 1 took a program of 100 s; its H = 4 group was resumed from a
    checkpoint: its last program's wall is 30 s, but its compile (10 s) and its phases summed
    over both programs (prefill 0 + train 350 + evaluate 40) make 400 s. The line through them
    is 100 H seconds: the groups still to run at H = 2 and 8 take 200 s and 800 s."""
    text = COVERAGE_SUITE.replace("horizon = [0, 1, 2]", "horizon = [0, 1, 2, 4, 8]")
    plan, by_label, tags = cover_plan(tmp_path, text)
    rows = []

    def record(label, wall, seeds=None, **phases):
        for r in by_label[label].run_ids()[:seeds]:
            program = {"started_at": label, "program_seeds": "0,1"}
            rows.append({"run_id": r, "wall_s": wall, "compile_s": 10.0, **program, **phases})

    record("sac-retrace H=1 P=1", 100.0, resumed_from_interval=0, train_s=80.0, evaluate_s=5.0)
    record(
        "sac-retrace H=4 P=1",
        30.0,
        resumed_from_interval=3,
        prefill_s=0.0,
        train_s=350.0,
        evaluate_s=40.0,
    )
    record("sac H=0 P=1", 50.0, seeds=1, resumed_from_interval=0)  # half a group; no line
    runs = pd.DataFrame(rows).assign(status="complete", **tags)
    walls = coverage.walls_of(runs)
    assert sorted(seconds for _, seconds in walls.values()) == [50.0, 100.0, 100.0, 400.0, 400.0]
    lines = coverage.wall_estimates(plan.groups, walls)
    retrace = coverage.method_key(by_label["sac-retrace H=1 P=1"])
    assert lines[retrace] == pytest.approx((0.0, 100.0), abs=1e-9)
    # Another suite's group of the same label but another spec (here: the other model
    # schedule) is another method: no estimate from Retrace's line.
    at_2 = by_label["sac-retrace H=2 P=1"]
    schedule = "cpu" if at_2.spec.model_schedule == "paper" else "paper"
    other = dataclasses.replace(at_2, spec=dataclasses.replace(at_2.spec, model_schedule=schedule))
    assert by_label["sac-retrace H=2 P=1"].label == other.label
    assert coverage._estimate(by_label["sac-retrace H=2 P=1"], lines) == pytest.approx(200.0)
    assert coverage._estimate(other, lines) is None
    table, _ = coverage.coverage(runs)
    (row,) = table.to_dict("records")
    assert row["still_to_run"] == "sac H=0 P=1 (seed 1 left); sac-retrace H=2,8 P=1"
    # the two whole Retrace groups and plain SAC's recorded seed: 550 s, 0.2 h
    assert row["hours_done"] == round(550.0 / 3600, 1) == 0.2
    assert row["est_hours"] == round(1000.0 / 3600, 1)  # 0.3
    assert row["unestimated"] == 1  # plain SAC: no whole group recorded, no estimate
    # A group measured by `vebench time` takes its quietest measurement: plain SAC's 1440 s at
    # load 1 of 2 cores (not 600 s at load 8, nor 2880 s at load 3, nor the median); a
    # measurement of another seed count (5 s, at load 0) is another program.
    sac = by_label["sac H=0 P=1"]
    timed = tmp_path / "timed"
    for name, train_s, load, seeds in (
        ("a", 600.0, 8.0, sac.seeds),
        ("b", 1440.0, 1.0, sac.seeds),
        ("c", 2880.0, 3.0, sac.seeds),
        ("d", 5.0, 0.0, (0,)),
    ):
        write_timings(timed, {sac.spec: train_s}, host_load=load, name=name, seeds=seeds)
    timings = data.timed_configurations(timed, pd.DataFrame())  # these runs have no settings
    (row,) = coverage.coverage(runs, timings)[0].to_dict("records")
    assert row["est_hours"] == round((1000.0 + 1440.0) / 3600, 1)  # 0.7
    assert (row["timed"], row["unestimated"]) == (1, 0)


def test_a_timed_groups_hours_are_its_measurement_times_its_methods_wall_over_measurement(
    tmp_path,
):
    """Retrace's groups at H = 1 and 2 took programs of 100 s and 230 s where `vebench time`
    measured 200 s and 400 s: its scale is the median of 0.5 and 0.575, 0.5375, and its groups
    still to run, measured at 1000 s (H = 4) and 2000 s (H = 8), are estimated at 537.5 s and
    1075 s. Plain SAC, measured at 300 s with no recorded group, keeps its measurement; so does
    Retrace where only one of its groups is both recorded and measured (one ratio: no scale)."""
    text = COVERAGE_SUITE.replace("horizon = [0, 1, 2]", "horizon = [0, 1, 2, 4, 8]")
    plan, by_label, tags = cover_plan(tmp_path, text)
    store = tmp_path / "store"
    for h, wall in ((1, 100.0), (2, 230.0)):
        spec = by_label[f"sac-retrace H={h} P=1"].spec
        add_group(store, spec, lambda s: 5.0, wall_s=wall, tags=tags, seeds=(0, 1))
    res = data.load(store)
    walls = coverage.walls_of(res.runs)
    measured = {"sac H=0 P=1": 300.0, **{f"sac-retrace H={h} P=1": 200.0 * h for h in (1, 2)}}
    measured |= {"sac-retrace H=4 P=1": 1000.0, "sac-retrace H=8 P=1": 2000.0}

    def timings_of(labels):
        root = tmp_path / f"timed-{len(labels)}"
        seconds = {by_label[label].spec: measured[label] for label in labels}
        write_timings(root, seconds, host_load=1.0, seeds=by_label[labels[0]].seeds)
        return data.timed_configurations(root, res.runs)

    timed = coverage.timed_seconds(timings_of(list(measured)))
    scales = coverage.timed_scales(plan.groups, walls, timed)
    retrace = coverage.method_key(by_label["sac-retrace H=4 P=1"])
    assert scales == {retrace: pytest.approx(0.5375)}
    estimate = {
        label: coverage._group_estimate(by_label[label], walls, timed, scales, {})
        for label in ("sac H=0 P=1", "sac-retrace H=4 P=1", "sac-retrace H=8 P=1")
    }
    assert estimate == {
        "sac H=0 P=1": (300.0, True),
        "sac-retrace H=4 P=1": (pytest.approx(537.5), True),
        "sac-retrace H=8 P=1": (pytest.approx(1075.0), True),
    }
    (row,) = coverage.coverage(res.runs, timings_of(list(measured)))[0].to_dict("records")
    assert row["est_hours"] == round((300.0 + 537.5 + 1075.0) / 3600, 1)  # 0.5, not 0.9
    assert (row["timed"], row["unestimated"]) == (3, 0)
    without_h2 = [label for label in measured if label != "sac-retrace H=2 P=1"]
    timed = coverage.timed_seconds(timings_of(without_h2))
    assert coverage.timed_scales(plan.groups, walls, timed) == {}
    (row,) = coverage.coverage(res.runs, timings_of(without_h2))[0].to_dict("records")
    assert row["est_hours"] == round((300.0 + 1000.0 + 2000.0) / 3600, 1)  # 0.9


def test_the_seeds_a_group_trained_apart_lacks_are_estimated_at_its_one_seed_programs(tmp_path):
    """Three seeds a group. Retrace H=1 trained a seed at a time (`--seeds-apart`): seeds 0 and 1
    in programs of 60 s and 70 s, seed 2 left: 65 s, its seeds' mean, and not the 900 s that
    `vebench time` measured for its whole group's program. Retrace H=2's seeds 0 and 1 came from
    one program (a suite whose seed list grew): `vebench run` trains it whole again, so its
    measured 400 s holds. Plain SAC: nothing recorded, nothing measured, no line."""
    _, by_label, tags = cover_plan(tmp_path, COVERAGE_SUITE.replace("seeds = 2", "seeds = 3"))
    store = tmp_path / "store"
    retrace1, retrace2 = by_label["sac-retrace H=1 P=1"], by_label["sac-retrace H=2 P=1"]
    add_group(store, retrace1.spec, lambda s: 5.0, wall_s=60.0, tags=tags, seeds=(0,))
    add_group(store, retrace1.spec, lambda s: 6.0, wall_s=70.0, tags=tags, seeds=(1,))
    add_group(store, retrace2.spec, lambda s: 7.0, wall_s=230.0, tags=tags, seeds=(0, 1))
    res = data.load(store)
    walls = coverage.walls_of(res.runs)
    assert coverage.seeds_left_seconds(retrace1, walls) == 65.0
    assert coverage.seeds_left_seconds(retrace2, walls) is None
    assert coverage.seeds_left_seconds(by_label["sac H=0 P=1"], walls) is None
    timed = tmp_path / "timed"
    measured = {retrace1.spec: 900.0, retrace2.spec: 400.0}
    write_timings(timed, measured, host_load=1.0, seeds=retrace1.seeds)
    timings = data.timed_configurations(timed, res.runs)
    (row,) = coverage.coverage(res.runs, timings)[0].to_dict("records")
    assert row["still_to_run"] == "sac H=0 P=1; sac-retrace H=1,2 P=1 (seed 2 left)"
    assert row["est_hours"] == round((65.0 + 400.0) / 3600, 1)  # 0.1, not (900 + 400) s: 0.4
    assert (row["timed"], row["unestimated"]) == (1, 1)


def test_a_group_trained_a_seed_at_a_time_is_timed_as_its_programs(tmp_path):
    """Plain SAC trained whole (seeds 0 and 1: one program of 100 s, compile 20 s); Retrace H=1
    a seed at a time (`--seeds 0`, then `--seeds 1`: programs of 60 s and 70 s); Retrace H=2
    whole (230 s). Coverage: H=1's group took 130 s, the sum of its programs (not the 70 s of
    the longest); the line through 130 s at H=1 and 230 s at H=2 gives H=4 430 s. Time table:
    H=1's cell is the median of its one-seed programs (40 s, 50 s: 45 s) in a row of its own,
    without a ratio (no plain one-seed program to compare it with); H=2 keeps plain SAC's
    (210 s / 80 s)."""
    text = COVERAGE_SUITE.replace("horizon = [0, 1, 2]", "horizon = [0, 1, 2, 4]")
    plan, by_label, tags = cover_plan(tmp_path, text)
    store = tmp_path / "store"
    add_group(
        store, by_label["sac H=0 P=1"].spec, lambda s: 10.0, wall_s=100.0, tags=tags, seeds=(0, 1)
    )
    retrace1 = by_label["sac-retrace H=1 P=1"].spec
    add_group(store, retrace1, lambda s: 5.0, wall_s=60.0, tags=tags, seeds=(0,))
    add_group(store, retrace1, lambda s: 6.0, wall_s=70.0, tags=tags, seeds=(1,))
    retrace2 = by_label["sac-retrace H=2 P=1"].spec
    add_group(store, retrace2, lambda s: 7.0, wall_s=230.0, tags=tags, seeds=(0, 1))
    res = data.load(store)
    walls = coverage.walls_of(res.runs)
    assert coverage.group_wall(by_label["sac-retrace H=1 P=1"].run_ids(), walls) == 130.0
    assert coverage.group_wall(by_label["sac-retrace H=2 P=1"].run_ids(), walls) == 230.0
    lines = coverage.wall_estimates(plan.groups, walls)
    assert lines[coverage.method_key(by_label["sac-retrace H=1 P=1"])] == pytest.approx(
        (30.0, 100.0)
    )
    (row,) = coverage.coverage(res.runs)[0].to_dict("records")
    assert row["hours_done"] == round(460.0 / 3600, 1)
    assert (
        row["est_hours"] == round(430.0 / 3600, 1) and row["still_to_run"] == "sac-retrace H=4 P=1"
    )
    table = timetable.measured(data.per_run(res))
    cells = table.set_index(["method", "horizon", "seeds_per_program"])
    one = cells.loc[("SAC-Retrace", 1, 1)]
    assert (one.seconds, one.programs) == (45.0, 2) and math.isnan(one.ratio_h0)
    assert cells.loc[("SAC-Retrace", 2, 2), "ratio_h0"] == pytest.approx(210.0 / 80.0)
    rows = timetable.wide(table, compare_paper=False)
    retrace = rows[rows.method == "SAC-Retrace"]
    assert retrace["seeds/program"].tolist() == ["2", "1"]
    assert retrace["H=1"].tolist() == ["", "45s"]
    assert retrace["H=2"].tolist() == ["3m30s (x2.6)", ""]


def test_training_seconds_of_a_resumed_run_sum_its_phases_over_its_programs():
    """Unresumed: wall 100 minus compile 20. Resumed from interval 3: its wall (30) and compile
    (10) are its last program's; its phases over both programs are 0 + 350 + 40 + 5."""
    runs = pd.DataFrame(
        {
            "wall_s": [100.0, 30.0],
            "compile_s": [20.0, 10.0],
            "resumed_from_interval": [0, 3],
            "prefill_s": [1.0, 0.0],
            "train_s": [70.0, 350.0],
            "evaluate_s": [5.0, 40.0],
            "target_variance_s": [np.nan, 5.0],
        }
    )
    assert data.training_seconds(runs).tolist() == [80.0, 395.0]


def test_coverage_merges_labels_that_differ_only_in_h():
    from vebench.report.coverage import compact

    labels = ["sac H=0 P=1", "sac-ce-oracle H=1 P=1 d=0.8", "sac-ce-oracle H=10 P=1 d=0.8"]
    labels += ["sac-ce-oracle H=3 P=1 d=0.9", "no horizon here"]
    assert compact(labels) == (
        "sac H=0 P=1; sac-ce-oracle H=1,10 P=1 d=0.8; sac-ce-oracle H=3 P=1 d=0.9; no horizon here"
    )
    assert compact([]) == ""


def test_a_report_written_again_removes_its_own_files_that_it_no_longer_writes(worlds, tmp_path):
    out = tmp_path / "report"
    write.write(write.build(worlds["holds"], "holds"), out)
    assert (out / "target_variance.png").is_file()
    (out / "notes.txt").write_text("the user's own file")
    add_group(tmp_path / "partial", RunSpec(env="inverted_pendulum"), lambda s: 900 + noise(s))
    rep = write.build(data.load(tmp_path / "partial"), "partial")  # H = 0 only: no figures
    write.write(rep, out)
    left = sorted(p.name for p in out.iterdir())
    assert not list(out.glob("*.png"))  # every figure of the first report is gone
    assert left == sorted(
        [write.MANIFEST, "notes.txt", "report.md", "index.html"]
        + [f"{name}.csv" for name in rep.tables]
    )
    assert (out / write.MANIFEST).read_text().split() == sorted(
        ["report.md", "index.html"] + [f"{name}.csv" for name in rep.tables]
    )


def test_a_run_in_two_stores_counts_once(tmp_path):
    spec = RunSpec(env="inverted_pendulum").resolve()
    for store in ("a", "b"):
        add_group(tmp_path / store, spec, lambda s: 900 + noise(s))
    res = data.load(tmp_path)
    assert len(res.runs) == len(SEEDS) and res.runs.run_id.is_unique
    assert set(res.runs.run_id) == {run_id(spec, s) for s in SEEDS}


def test_run_ids_that_look_like_numbers_stay_text(tmp_path):
    """'45800455e499' is a valid id (12 hex digits) and also a float literal."""
    row = {"run_id": "45800455e499", "seed": 0, "status": "complete"}
    metrics = pd.DataFrame(
        {"run_id": [row["run_id"]], "env_step": [1], "metric": ["x"], "value": [1.0]}
    )
    results.write_run(tmp_path, row, metrics)
    results.consolidate(tmp_path)
    assert list(results.load_metrics(tmp_path).run_id) == ["45800455e499"]
    assert list(results.read_table(tmp_path / "metrics.csv").run_id) == ["45800455e499"]


def test_written_files_are_readable_by_others_as_the_umask_allows(tmp_path):
    """Atomic writes create their temporary file with mode 0666 less the umask, as any file."""
    import os
    import stat

    umask = os.umask(0o022)
    try:
        results.atomic_write(tmp_path / "a.csv", "x\n")
    finally:
        os.umask(umask)
    mode = stat.S_IMODE(os.stat(tmp_path / "a.csv").st_mode)
    assert mode == 0o644


def test_a_claim_without_cells_or_seeds_says_so():
    few = claims.Cell(2, "w", "s", stats.Estimate(1.0, 0.0, 2.0, 2), "too few seeds (n = 2)")
    assert claims.claim_verdict([]) == ("not enough data", None)
    assert claims.claim_verdict([few])[0] == "too few seeds (n = 2)"


def test_report_out_must_not_be_a_file(tmp_path):
    add_group(tmp_path / "res", RunSpec(env="inverted_pendulum"), lambda s: 900 + noise(s))
    out = tmp_path / "taken"
    out.write_text("mine")
    result = CliRunner().invoke(app, ["report", str(tmp_path / "res"), "--out", str(out)])
    assert result.exit_code == 2 and "is a file; allowed: a directory" in result.output
    assert out.read_text() == "mine"


def test_diverged_run_rule_holds_the_last_return_to_the_end_of_the_budget():
    steps, returns = np.array([1000.0, 2000.0]), np.array([10.0, 30.0])
    # held to 4000: trapezoids (10 + 30) / 2 * 1000 + 30 * 2000 = 80000 over a span of 3000
    held = data.scores(steps, returns, budget_end=4000.0)
    assert held["final"] == 30.0 and held["auc"] == pytest.approx(80000.0 / 3000.0)
    assert data.scores(steps, returns, budget_end=None)["auc"] == pytest.approx(20.0)


def test_a_diverged_run_is_scored_by_the_rule_and_counted_in_the_divergence_figure(worlds):
    res = worlds["holds"]
    scored = data.per_run(res).set_index("run_id")
    diverged = res.runs[res.runs.status == "diverged"]
    assert len(diverged) > 0
    for _, run in diverged.iterrows():
        curve = data.metric_frame(res, "eval_return").query("run_id == @run.run_id")
        assert curve.env_step.max() == STEPS[-2] + 1  # the record stops where it diverged
        expected = data.scores(
            curve.env_step.to_numpy(float), curve.value.to_numpy(float), float(run.steps)
        )
        assert scored.loc[run.run_id, "auc"] == pytest.approx(expected["auc"])
    fig = figures.divergence_rates(res.runs)
    shares = [line.get_ydata() for ax in fig.axes for line in ax.lines]
    assert any(np.any(np.asarray(y) > 0) for y in shares)


def _chromium() -> str | None:
    import shutil

    return next(
        (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p),
        None,
    )


@pytest.mark.skipif(
    _chromium() is None, reason="no Chromium here (Debian: apt-get install chromium)"
)
def test_the_report_page_renders_in_a_real_browser(worlds, tmp_path):
    """Headless Chromium loads the page: every figure decodes and nothing is wider than the
    window (the page's own check, read back from the DOM); the claims come first."""
    import html as html_lib
    import json
    import re
    import subprocess

    rep = write.build(worlds["holds"], "holds")
    page = write.write(rep, tmp_path / "rep")
    done = subprocess.run(
        [
            _chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--window-size=1280,900",
            "--virtual-time-budget=20000",
            "--dump-dom",
            page.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    found = re.search(r'data-selfcheck="([^"]*)"', done.stdout)
    assert found, done.stderr[-2000:]
    check = json.loads(html_lib.unescape(found.group(1)))
    assert check["images"] == len(rep.figures) > 5
    assert check["broken"] == [] and check["overflowing"] == []
    assert check["page_width"] <= check["window_width"]
    headings = re.findall(r"<h2 id=['\"]([^'\"]+)", done.stdout)
    assert headings[0] == "claims"


def test_the_wide_time_table_keeps_the_paper_order_of_environments():
    long = pd.DataFrame(
        {
            "setting": ["inverted_pendulum", "cartpole_swingup"],
            "method": ["SAC", "SAC"],
            "horizon": [0, 0],
            "seconds": [60.0, 600.0],
            "ratio_h0": [1.0, 1.0],
            "device": ["cpu:cpu"] * 2,
            "seeds_per_program": [3, 3],
            "host_load": [np.nan] * 2,
            "host_cores": [np.nan] * 2,
        }
    )
    wide = timetable.wide(long, compare_paper=False)
    assert list(wide.setting) == ["inverted_pendulum", "cartpole_swingup"]


def test_markdown_table_writes_missing_values_empty_in_any_column():
    """A float column (NaN), a text column with a missing value (as `seeds_for_power` has for a
    timing claim: pandas 3 keeps it missing through astype(str)) and a '|' in a cell."""
    from vebench.report.markdown import markdown_table

    df = pd.DataFrame(
        {"x": [1.23456, np.nan], "power": ["more than 100", np.nan], "note": ["a|b", None]}
    )
    assert markdown_table(df) == (
        "| x | power | note |\n|---|---|---|\n| 1.235 | more than 100 | a/b |\n|  |  |  |"
    )

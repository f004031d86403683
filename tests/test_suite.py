"""Suites as data: every file in suites/ loads, the grids expand to the paper's counts, bad files
are refused on load with a message naming the file, the key and what is allowed; `vebench list`
and the bad-input paths of `vebench run`. Nothing here trains."""

import textwrap

import pytest
from typer.testing import CliRunner

from vebench import suite as suites
from vebench.cli import app
from vebench.envs import ENV_DEFAULTS
from vebench.suite import SuiteError

FIVE_ENVS = {"inverted_pendulum", "cartpole_swingup", "hopper", "walker2d", "halfcheetah"}
STUDIES = (
    "diminishing-horizon",
    "model-accuracy",
    "particles",
    "ddpg-determinism",
    "discount-ablation",
    "target-variance",
    "model-schedule",
)

# (suite, scale) -> (seed groups, runs), with the arithmetic.
COUNTS = {
    # 5 envs x (5 methods x 6 horizons H > 0 + 1 plain SAC at H = 0) = 155 groups; x 9 seeds.
    ("diminishing-horizon", "paper"): (5 * (5 * 6 + 1), 5 * (5 * 6 + 1) * 9),
    # 2 envs x 31 groups; x 3 seeds.
    ("diminishing-horizon", "cpu"): (2 * 31, 2 * 31 * 3),
    # InvertedPendulum x (5 methods x H = 2 + 1 plain SAC); x 2 seeds.
    ("diminishing-horizon", "smoke"): (6, 12),
    # the same grid with DDPG.
    ("ddpg-determinism", "paper"): (155, 1395),
    ("ddpg-determinism", "cpu"): (62, 186),
    ("ddpg-determinism", "smoke"): (6, 12),
    # 5 envs x 2 expansions x 2 models x 6 horizons (H = 0 has no model); x 9 seeds.
    ("model-accuracy", "paper"): (5 * 2 * 2 * 6, 5 * 2 * 2 * 6 * 9),
    ("model-accuracy", "cpu"): (2 * 24, 2 * 24 * 3),
    ("model-accuracy", "smoke"): (4, 8),
    # 5 envs x (4 methods x 6 horizons + SAC with P = 30 at H = 0 + AE P = 10 at H = 0 with
    # oracle and learned) = 135 groups; x 9 seeds.
    ("particles", "paper"): (5 * (4 * 6 + 1 + 2), 5 * 27 * 9),
    ("particles", "cpu"): (2 * 27, 2 * 27 * 3),
    ("particles", "smoke"): (4 + 1 + 2, 14),
    # 4 discounts x (6 horizons + 1 plain SAC at H = 0); x 9 seeds.
    ("discount-ablation", "paper"): (4 * 7, 4 * 7 * 9),
    # 4 discounts x (4 horizons up to 10 + 1); x 3 seeds.
    ("discount-ablation", "cpu"): (4 * 5, 4 * 5 * 3),
    ("discount-ablation", "smoke"): (2 * 2, 8),
    # target-variance: one plain SAC run per environment with the target analysis; the paper's
    # figure is one training run (one seed); the cpu scale has 3, the fewest for a verdict.
    ("target-variance", "paper"): (5, 5),
    ("target-variance", "cpu"): (1, 3),
    ("target-variance", "smoke"): (1, 2),
    # 5 envs x 2 model schedules x (CE oracle and learned at H = 5 + plain SAC at H = 0).
    ("model-schedule", "paper"): (5 * 2 * 3, 5 * 2 * 3 * 9),
    ("model-schedule", "cpu"): (2 * 3, 2 * 3 * 3),
    ("model-schedule", "smoke"): (2 * 3, 2 * 3 * 2),
    # 7 method rows x 2 seeds.
    ("smoke", "smoke"): (7, 14),
}


@pytest.fixture(scope="module")
def loaded():
    return {s.name: s for s in suites.load_all()}


def test_every_study_is_a_suite_with_three_scales(loaded):
    assert set(loaded) == set(STUDIES) | {"smoke"}
    for name in STUDIES:
        assert list(loaded[name].scales) == ["smoke", "cpu", "paper"], name
    assert list(loaded["smoke"].scales) == ["smoke"]


@pytest.mark.parametrize("suite,scale", sorted(COUNTS))
def test_grid_counts(loaded, suite, scale):
    s = loaded[suite].scale(scale)
    assert (len(s.groups), s.runs) == COUNTS[(suite, scale)]
    assert len({g.spec for g in s.groups}) == len(s.groups)  # no group twice
    ids = [rid for g in s.groups for rid in g.run_ids()]
    assert len(set(ids)) == len(ids) == s.runs  # no run twice


def test_paper_scale_is_the_papers_grid(loaded):
    s = loaded["diminishing-horizon"].scale("paper")
    assert {g.spec.env for g in s.groups} == FIVE_ENVS
    assert all(g.seeds == tuple(range(9)) for g in s.groups)
    for g in s.groups:  # the paper's budgets and settings
        d = ENV_DEFAULTS[g.spec.env]
        assert (
            g.spec.steps,
            g.spec.num_envs,
            g.spec.min_replay,
            g.spec.batch_size,
            g.spec.discount,
        ) == (d.steps, d.num_envs, d.min_replay, d.batch_size, d.discount)
    methods = {(g.spec.method, g.spec.horizon) for g in s.groups}
    for m in ("sac-ce-oracle", "sac-ce-learned", "sac-ae-oracle", "sac-ae-learned", "sac-retrace"):
        assert {h for mm, h in methods if mm == m} == {1, 3, 5, 10, 20, 30}
    h0 = [g for g in s.groups if g.spec.horizon == 0]
    assert len(h0) == 5 and {g.spec.method for g in h0} == {"sac"}  # shared plain SAC
    ddpg = loaded["ddpg-determinism"].scale("paper")
    assert {g.spec.agent for g in ddpg.groups} == {"ddpg"}


def test_particles_and_discounts(loaded):
    p = loaded["particles"].scale("paper")
    assert {(g.spec.expansion, g.spec.particles) for g in p.groups if g.spec.horizon > 0} == {
        ("critic", 30),
        ("actor", 10),
    }
    assert {(g.spec.method, g.spec.particles) for g in p.groups if g.spec.horizon == 0} == {
        ("sac", 30),
        ("sac-ae-oracle", 10),
        ("sac-ae-learned", 10),
    }
    d = loaded["discount-ablation"].scale("paper")
    assert {g.spec.env for g in d.groups} == {"inverted_pendulum"}
    assert sorted({g.spec.discount for g in d.groups}) == [0.8, 0.9, 0.95, 0.99]


def test_shared_runs_between_suites(loaded):
    """model-accuracy's runs are diminishing-horizon's CE/AE runs (same ids: one DIR serves both);
    discount 0.95 is InvertedPendulum's own, so those runs are diminishing-horizon's too."""

    def ids(suite):
        return {r for g in loaded[suite].scale("paper").groups for r in g.run_ids()}

    assert ids("model-accuracy") <= ids("diminishing-horizon")
    assert len(ids("discount-ablation") & ids("diminishing-horizon")) == 7 * 9
    # model-schedule's cpu-schedule groups at the cpu scale are diminishing-horizon's, its paper
    # ones its own (a paper-schedule setting holds its own oracle and plain SAC).
    schedule = loaded["model-schedule"].scale("cpu").groups
    dh = {r for g in loaded["diminishing-horizon"].scale("cpu").groups for r in g.run_ids()}
    for g in schedule:
        assert (
            set(g.run_ids()) <= dh if g.spec.model_schedule == "cpu" else not set(g.run_ids()) & dh
        )
    assert {(g.spec.model_schedule, g.spec.method) for g in schedule} == {
        (m, f) for m in ("cpu", "paper") for f in ("sac", "sac-ce-oracle", "sac-ce-learned")
    }


def test_smoke_suite_covers_every_kind(loaded):
    specs = [g.spec for g in loaded["smoke"].scale("smoke").groups]
    assert {s.agent for s in specs} == {"sac", "ddpg"}
    assert {s.expansion for s in specs} == {"none", "critic", "actor", "retrace"}
    assert {s.model for s in specs} == {"none", "oracle", "learned"}
    assert "hopper" in {s.env for s in specs} and max(s.particles for s in specs) > 1
    assert any(s.tv_horizons for s in specs)  # the target-variance kind of run


def test_target_variance_is_the_papers_analysis(loaded):
    s = loaded["target-variance"].scale("paper")
    assert {g.spec.env for g in s.groups} == FIVE_ENVS
    for g in s.groups:
        assert (g.spec.agent, g.spec.expansion, g.spec.horizon) == ("sac", "none", 0)
        assert g.spec.tv_horizons == (0, 1, 3, 5, 10, 20, 30)
        assert (g.spec.tv_particles, g.spec.tv_mc_steps, g.spec.tv_samples, g.spec.evals) == (
            100,
            300,
            10_000,
            25,
        )


def test_only_keeps_the_matching_groups(loaded):
    s = loaded["diminishing-horizon"].scale("cpu")
    part = s.only(suites.parse_only(["env=inverted_pendulum", "expansion=none,retrace"]))
    assert [(g.spec.method, g.spec.horizon) for g in part.groups] == [("sac", 0)] + [
        ("sac-retrace", h) for h in (1, 3, 5, 10, 20, 30)
    ]
    assert part.runs == 7 * 3 and {g.spec.env for g in part.groups} == {"inverted_pendulum"}
    assert len(s.only({"horizon": ("0", "5")}).groups) == 2 * (1 + 5)
    with pytest.raises(SuiteError, match="--only: unknown field 'envx'; allowed: action_repeat"):
        s.only({"envx": ("1",)})
    with pytest.raises(
        SuiteError, match="--only env=mars: no seed group of diminishing-horizon/cpu matches"
    ):
        s.only({"env": ("mars",)})
    with pytest.raises(SuiteError, match="--only 'env'; allowed: FIELD=VALUE"):
        suites.parse_only(["env"])


def test_seeds_apart_gives_each_seed_a_group_of_its_own(loaded):
    s = loaded["diminishing-horizon"].scale("cpu").only({"env": ("cartpole_swingup",)})
    apart = s.with_seeds((0, 4)).seeds_apart()
    assert len(apart.groups) == 2 * len(s.groups) and apart.runs == 2 * len(s.groups)
    assert [g.seeds for g in apart.groups[:4]] == [(0,), (4,), (0,), (4,)]
    assert [g.spec for g in apart.groups[:4]] == [s.groups[0].spec] * 2 + [s.groups[1].spec] * 2
    together = [rid for g in s.with_seeds((0, 4)).groups for rid in g.run_ids()]
    assert [rid for g in apart.groups for rid in g.run_ids()] == together
    assert apart.cost == s.with_seeds((0, 4)).cost


GOOD = """
seeds = 2
[fixed]
env = "point_mass"
[grid]
horizon = [0, 1]
[[methods]]
expansion = "critic"
model = "oracle"
[scales.smoke]
"""

BAD = [
    ("grids = 1\n" + GOOD, "grids: unknown key; allowed: description, paper, seeds"),
    (GOOD + "[scales.huge]\n", "scales.huge: unknown key; allowed: smoke, cpu, paper"),
    (GOOD + "grd = 1\n", "scales.smoke.grd: unknown key; allowed: description, seeds"),
    (
        GOOD.replace("horizon = [0, 1]", "horizn = [0, 1]"),
        "grid.horizn: unknown spec key 'horizn'; allowed: action_repeat",
    ),
    (
        GOOD.replace('env = "point_mass"', 'env = "pong"'),
        "fixed.env: unknown env 'pong'; allowed: inverted_pendulum, cartpole_swingup",
    ),
    (
        GOOD.replace('model = "oracle"', 'model = "perfect"'),
        "methods[0].model: unknown model 'perfect'; allowed: none, oracle, learned",
    ),
    (GOOD.replace("horizon = [0, 1]", 'horizon = ["1"]'), "grid.horizon: '1' is not an integer"),
    (GOOD.replace("horizon = [0, 1]", "horizon = []"), "grid.horizon: an axis is a non-empty list"),
    (GOOD.replace("horizon = [0, 1]", "horizon = [1, 1]"), "grid.horizon: duplicate value"),
    (
        GOOD.replace('model = "oracle"', ""),
        "scales.smoke run {expansion='critic', horizon=0}: expansion 'critic' needs a model",
    ),
    (
        GOOD + "fixed = {steps = 100}\n",
        "scales.smoke run {expansion='critic', model='oracle', horizon=0}: min_replay (256) must "
        "be below steps (100)",
    ),
    (
        GOOD.replace('env = "point_mass"', 'env = "point_mass"\nhorizon = 2'),
        "scales.smoke grid.horizon: is also set in fixed",
    ),
    (GOOD.replace("seeds = 2", ""), "scales.smoke.seeds: missing"),
    (GOOD.replace("seeds = 2", "seeds = 0"), "seeds: 0; allowed: a positive integer N"),
    (GOOD.replace("[scales.smoke]", ""), "scales: a suite needs at least one scale"),
    (
        GOOD + "[scales.paper]\nfixed.particles = 0\n",
        "scales.paper run {expansion='critic', model='oracle', horizon=0}: particles must be >= 1",
    ),
    ("seeds = [", "not valid TOML"),
]


@pytest.mark.parametrize("text,message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_suites_are_refused_on_load(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(textwrap.dedent(text))
    with pytest.raises(SuiteError) as info:
        suites.load(str(path))
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value), str(info.value)


def test_good_suite_and_shared_h0(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    s = suites.load(str(path)).scale("smoke")
    assert [g.spec.method for g in s.groups] == ["sac", "sac-ce-oracle"]  # H = 0 is plain SAC
    assert [g.seeds for g in s.groups] == [(0, 1), (0, 1)]
    with pytest.raises(SuiteError, match="unknown scale 'paper' for suite 'good'; allowed: smoke"):
        suites.load(str(path)).scale("paper")


def test_unknown_suite_names_the_allowed_ones():
    with pytest.raises(
        SuiteError, match="unknown suite 'nope'; allowed: ddpg-determinism, diminishing-horizon"
    ):
        suites.load("nope")


def test_list_shows_every_suite_and_scale():
    result = CliRunner().invoke(app, ["list"])
    assert result.exit_code == 0, result.output
    for name in STUDIES:
        assert f"{name}: " in result.output
    assert "  paper                     155   1395   867,636,432" in result.output


@pytest.mark.parametrize(
    "args,message",
    [
        (["nope", "--scale", "smoke"], "unknown suite 'nope'; allowed: ddpg-determinism"),
        (["smoke", "--scale", "huge"], "unknown scale 'huge' for suite 'smoke'; allowed: smoke"),
        (["diminishing-horizon", "--scale", "big"], "allowed: smoke, cpu, paper"),
        (["smoke", "--scale", "smoke", "--only", "env=mars"], "--only env=mars: no seed group"),
        (["smoke", "--scale", "smoke", "--only", "horizon"], "--only 'horizon'; allowed"),
    ],
)
def test_run_bad_input_exits_2_and_writes_nothing(tmp_path, args, message):
    out, cache = tmp_path / "out", tmp_path / "cache"
    result = CliRunner().invoke(app, ["run", *args, "--out", str(out), "--cache-dir", str(cache)])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], result.output
    assert not out.exists() and not cache.exists()


def test_run_refuses_a_bad_suite_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace("horizon = [0, 1]", "horizon = [0, -1]"))
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app,
        [
            "run",
            str(path),
            "--scale",
            "smoke",
            "--out",
            str(out),
            "--cache-dir",
            str(tmp_path / "cache"),
        ],
    )
    assert result.exit_code == 2 and "horizon must be >= 0, got -1" in result.output
    assert not out.exists()

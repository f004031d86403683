"""RunSpec defaults, ids and validation."""

import pytest

from vebench.spec import RunSpec, SpecError, parse_seeds, run_id


def test_resolve_fills_the_paper_defaults():
    spec = RunSpec(env="halfcheetah", expansion="retrace", horizon=5).resolve()
    assert (spec.steps, spec.num_envs, spec.min_replay, spec.batch_size) == (
        999_936,
        128,
        65_536,
        512,
    )
    assert (spec.discount, spec.action_repeat, spec.backend) == (0.95, 1, "generalized")
    assert spec.method == "sac-retrace"


def test_run_id_is_stable_and_depends_on_seed_and_spec():
    a = RunSpec(env="inverted_pendulum").resolve()
    assert run_id(a, 0) == run_id(RunSpec(env="inverted_pendulum").resolve(), 0)
    assert run_id(a, 0) != run_id(a, 1)
    assert run_id(a, 0) != run_id(RunSpec(env="inverted_pendulum", particles=2).resolve(), 0)


def test_round_trip_through_dict():
    spec = RunSpec(env="hopper", expansion="actor", model="learned", horizon=3).resolve()
    assert RunSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(SpecError, match="unknown spec key 'horizn'"):
        RunSpec.from_dict({"horizn": 3})


def test_parse_seeds():
    assert parse_seeds("0,1,2") == [0, 1, 2]
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    with pytest.raises(SpecError):
        parse_seeds("-1")


def test_min_replay_must_hold_a_window():
    with pytest.raises(SpecError, match="too small for windows"):
        RunSpec(env="point_mass", expansion="retrace", horizon=30, min_replay=16).resolve()


@pytest.mark.parametrize(
    "expansion,model",
    [
        ("critic", "oracle"),
        ("critic", "learned"),
        ("actor", "oracle"),
        ("actor", "learned"),
        ("retrace", "none"),
    ],
)
def test_h0_is_the_plain_agent_with_its_run_id(expansion, model):
    spec = RunSpec(env="inverted_pendulum", expansion=expansion, model=model, horizon=0).resolve()
    plain = RunSpec(env="inverted_pendulum").resolve()
    assert (spec.expansion, spec.model) == ("none", "none")
    assert run_id(spec, 0) == run_id(plain, 0)


def test_actor_expansion_with_particles_keeps_its_h0():
    spec = RunSpec(expansion="actor", model="oracle", horizon=0, particles=10).resolve()
    assert spec.expansion == "actor"


def test_variant_and_schedule_are_validated_and_in_the_run_id():
    paper = RunSpec(env="hopper").resolve()
    brax = RunSpec(env="hopper", variant="brax").resolve()
    assert paper.variant == "paper" and paper.model_schedule == "paper"
    assert run_id(paper, 0) != run_id(brax, 0)
    assert run_id(paper, 0) != run_id(RunSpec(env="hopper", model_schedule="cpu").resolve(), 0)
    assert RunSpec(env="inverted_pendulum").resolve().backend == "analytic"
    assert RunSpec(env="inverted_pendulum", variant="brax").resolve().backend == "generalized"
    with pytest.raises(SpecError, match="unknown variant 'gym'; allowed: paper, brax"):
        RunSpec(variant="gym").resolve()
    with pytest.raises(SpecError, match="unknown model_schedule 'fast'; allowed: paper, cpu"):
        RunSpec(model_schedule="fast").resolve()
    with pytest.raises(SpecError, match="backend 'spring' is not available for inverted_pendulum"):
        RunSpec(backend="spring").resolve()

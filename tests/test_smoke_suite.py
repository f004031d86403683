"""The smoke suite end to end, `make test-long` (which `.ci/run` calls): one local
`vebench run smoke --scale smoke` from an empty compilation cache, started once for this module;
every run complete with every metric at every log interval, and `vebench report` of it; and the
same suite through a real single-node Slurm (skipped with one line where none can start),
trained beside the local run and sharing its cache, whose rows must equal the local run's.

The Slurm test comes first so that both runs train at the same time: on 2 cores the local run
takes one group at a time and the Slurm jobs (one in flight) the other core."""

import subprocess

import pytest
from slurm_cluster import unavailable_reason
from tiny_suite import (
    INTERVAL_METRICS,
    VEBENCH,
    BackgroundRun,
    assert_same_results,
    status,
    vebench_run,
)

from vebench import results
from vebench import suite as suites

pytestmark = pytest.mark.long

# Minutes on 2 cores: the local run took 6.7-7.9 minutes optimized on the host of 2026-12-18 and
# 318 s unoptimized beside the Slurm run on the AMD EPYC (family 23, model 1) of 2026-12-22.
SMOKE_TIMEOUT_S = 2700


@pytest.fixture(scope="module")
def local_smoke(tmp_path_factory):
    """The local run of the smoke suite (`.store`, `.cache`), started when first asked for;
    `.result()` waits for it. One group at a time when a Slurm cluster can run beside it
    (`--jobs 1`), else the default number of parallel groups."""
    root = tmp_path_factory.mktemp("smoke")
    store, cache = root / "local", root / "cache"
    jobs = ["--jobs", "1"] if unavailable_reason() is None else []
    command = [str(VEBENCH), "run", "smoke", "--scale", "smoke", "--out", str(store)]
    run = BackgroundRun(command + ["--cache-dir", str(cache), *jobs], store, cache, SMOKE_TIMEOUT_S)
    yield run
    run.stop()  # a test failed before waiting for it


def test_the_smoke_suite_through_slurm_gives_the_rows_of_a_local_run(slurm, local_smoke, tmp_path):
    """`vebench run smoke --executor slurm`, one job in flight, beside the local run and with
    its compilation cache: the same (run, step, metric) rows with the same values."""
    remote = tmp_path / "slurm"
    done = subprocess.run(
        vebench_run(
            "smoke", remote, local_smoke.cache, "--executor", "slurm", "--max-jobs-in-flight", "1"
        )
        + ["--wait"],
        capture_output=True,
        text=True,
        timeout=SMOKE_TIMEOUT_S,
    )
    print(done.stderr + done.stdout)
    assert done.returncode == 0, done.stderr[-3000:]
    assert_same_results(remote, local_smoke.result())
    shown = status(remote)
    print(shown)
    assert "suite smoke, scale smoke: 14 runs: 14 complete" in shown


def test_the_smoke_suite_records_every_metric_of_every_run_and_reports_them(local_smoke, tmp_path):
    """Every run of the local smoke run complete with every metric at every log interval (and
    the target analysis at every evaluation); then `vebench report` of it makes every figure
    the smoke suite's runs can make. (Wall times are printed, not asserted: speed claims
    belong to benchmarks.)"""
    out = local_smoke.result()
    scale = suites.load("smoke").scale("smoke")
    runs = results.load_runs(out).set_index("run_id")
    metrics = results.load_metrics(out)
    for g in scale.groups:
        for rid in g.run_ids():
            assert runs.loc[rid, "status"] == "complete", (g.label, rid)
            m = metrics[metrics.run_id == rid]
            counts = m.groupby("metric").size()
            assert set(counts.index) >= INTERVAL_METRICS, (
                g.label,
                INTERVAL_METRICS - set(counts.index),
            )
            assert (counts[list(INTERVAL_METRICS)] == g.spec.evals).all(), g.label
            finite = m[m.metric.isin(["eval_return", "critic_loss", "actor_loss"])].value
            assert finite.notna().all(), g.label
            if g.spec.model == "learned":
                assert m[m.metric == "model_error"].value.notna().all(), g.label
            for h in g.spec.tv_horizons:  # the target analysis at every evaluation
                for kind in ("wasserstein", "target_mean", "target_var"):
                    values = m[m.metric == f"tv_{kind}_h{h}"].value
                    assert len(values) == g.spec.evals and values.notna().all(), (g.label, h)
    # ... and the report of it: every figure the smoke suite's runs can make.
    report = subprocess.run(
        [str(VEBENCH), "report", str(out), "--out", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert report.returncode == 0, report.stderr[-3000:]
    assert f"report: {tmp_path / 'report' / 'index.html'}" in report.stdout
    pngs = {p.stem for p in (tmp_path / "report").glob("*.png")}
    assert {
        "learning_curves_sac",
        "learning_curves_ddpg",
        "horizon_sac",
        "target_variance",
    } <= pngs, pngs

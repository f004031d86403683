"""The `vebench` command line (Typer). Each command parses, validates, then calls a plain function.

Bad input exits with status 2 and one line on stderr naming the bad value and what is allowed,
before anything is written.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from vebench.spec import RunSpec, SpecError, parse_seeds

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="Benchmark suite for value expansion methods in model-based RL.")

DEFAULT_CACHE = Path(os.environ.get("VEBENCH_JAX_CACHE", Path.home() / ".cache" / "vebench" / "jax"))


def fail(message: str) -> None:
    """Print one error line and exit with status 2."""
    typer.echo(f"vebench: error: {message}", err=True)
    raise typer.Exit(2)


def enable_compilation_cache(cache_dir: Path | None) -> None:
    """Turn on JAX's persistent compilation cache (compiling a run takes tens of seconds on CPU)."""
    if cache_dir is None:
        return
    import jax

    cache_dir.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(cache_dir))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


@app.callback()
def main() -> None:
    """vebench: re-run the study of 'Diminishing Return of Value Expansion Methods in MBRL'."""


@app.command("train")
def train_cli(
    env: Annotated[str, typer.Option(help="inverted_pendulum, cartpole_swingup, hopper, walker2d, halfcheetah")] = "inverted_pendulum",
    variant: Annotated[str, typer.Option(help="paper (the authors' environments) or brax (Brax 0.14's)")] = "paper",
    agent: Annotated[str, typer.Option(help="sac or ddpg")] = "sac",
    expansion: Annotated[str, typer.Option(help="none, critic (CE), actor (AE) or retrace")] = "none",
    model: Annotated[str, typer.Option(help="none, oracle or learned (for critic/actor)")] = "none",
    horizon: Annotated[int, typer.Option(help="rollout horizon H >= 0")] = 0,
    particles: Annotated[int, typer.Option(help="targets averaged per sample, >= 1")] = 1,
    seeds: Annotated[str, typer.Option(help="e.g. 0,1,2 or 0-3; run as one vmapped program")] = "0",
    steps: Annotated[Optional[int], typer.Option(help="real agent steps (default: the env's budget)")] = None,
    evals: Annotated[int, typer.Option(help="evaluation points over the run")] = 10,
    backend: Annotated[Optional[str], typer.Option(help="physics backend (default: the env's)")] = None,
    model_schedule: Annotated[str, typer.Option(help="learned model's training: paper or cpu")] = "paper",
    out: Annotated[Path, typer.Option(help="results directory")] = Path("results"),
    cache_dir: Annotated[Optional[Path], typer.Option(help="JAX compilation cache")] = DEFAULT_CACHE,
) -> None:
    """Train one configuration for the given seeds and record every run in OUT."""
    try:
        seed_list = parse_seeds(seeds)
        spec = RunSpec(env=env, variant=variant, agent=agent, expansion=expansion, model=model,
                       horizon=horizon, particles=particles, steps=steps, evals=evals,
                       backend=backend, model_schedule=model_schedule).resolve()
    except SpecError as exc:
        fail(str(exc))
    if out.exists() and not out.is_dir():
        fail(f"--out {str(out)!r} is a file; allowed: a directory (new or existing)")
    enable_compilation_cache(cache_dir)
    from vebench.experiment import train_and_record

    def progress(i: int, row: dict) -> None:
        returns = ", ".join(f"{r:.1f}" for r in row["eval_return"])
        typer.echo(f"  interval {i + 1}/{spec.evals}: env steps {int(row['env_steps'][0])}, "
                   f"eval return [{returns}], {row['time_train_s'][0]:.1f}s", err=True)

    typer.echo(f"training {spec.method} H={spec.horizon} P={spec.particles} on {spec.env} "
               f"({spec.variant}, {spec.backend}) for {spec.steps} steps, seeds {seed_list}",
               err=True)
    rows = train_and_record(spec, seed_list, out, progress)
    for row in rows:
        detail = row["error"].splitlines()[0] if row["status"] == "failed" else \
            f"final return {row['final_return']:.1f}"
        if row.get("diverged_at_step") is not None:
            detail += f", diverged at step {row['diverged_at_step']}"
        typer.echo(f"run {row['run_id']} seed {row['seed']}: {row['status']}, {detail}, "
                   f"wall {row['wall_s']:.0f}s")
    typer.echo(f"results: {out / 'runs.csv'} and {out / 'metrics.csv'}")
    if any(r["status"] == "failed" for r in rows):
        sys.exit(1)


@app.command("list")
def list_cli(
    suite: Annotated[Optional[str], typer.Argument(help="one suite (default: all in suites/)")] = None,
) -> None:
    """Show the suites, their scales, seed groups, runs and a cost estimate."""
    from vebench import suite as suites

    try:
        loaded = [suites.load(suite)] if suite else suites.load_all()
    except suites.SuiteError as exc:
        fail(str(exc))
    typer.echo("cost: the sample-steps the updates evaluate, summed over runs: updates x batch "
               "x (1 + H x P), in units of 1e9; a relative measure (simulator steps and AE's "
               "backward pass cost more than it counts)")
    typer.echo(f"{'suite / scale':<24}{'groups':>7}{'runs':>7}{'env steps':>14}{'cost':>10}")
    for s in loaded:
        typer.echo(f"{s.name}: {s.description}")
        for name, scale in s.scales.items():
            typer.echo(f"  {name:<22}{len(scale.groups):>7}{scale.runs:>7}"
                       f"{scale.env_steps:>14,}{scale.cost / 1e9:>10.3g}  {scale.description}")


@app.command("run")
def run_cli(
    suite: Annotated[str, typer.Argument(help="a suite name (see `vebench list`) or a .toml path")],
    scale: Annotated[str, typer.Option(help="smoke, cpu or paper")],
    out: Annotated[Optional[Path], typer.Option(help="results directory (default results/SUITE/SCALE)")] = None,
    only: Annotated[Optional[list[str]], typer.Option(
        help="keep the seed groups whose FIELD is one of the values, e.g. env=hopper or "
             "expansion=none,retrace (repeatable; all must match)")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print the plan, write nothing")] = False,
    cache_dir: Annotated[Optional[Path], typer.Option(help="JAX compilation cache")] = DEFAULT_CACHE,
) -> None:
    """Run every run of SUITE at SCALE not yet done in OUT (run again to resume).

    --only runs part of a scale (one environment, some methods, a cluster node's share); the
    rest can be run later into the same OUT.

    Exit status: 0 if no run failed, 1 if any failed, 2 for bad input (nothing written).
    """
    from vebench import runner, suite as suites

    try:
        loaded = suites.load(suite)
        chosen = loaded.scale(scale)
        if only:
            chosen = chosen.only(suites.parse_only(only))
    except suites.SuiteError as exc:
        fail(str(exc))
    out = out if out is not None else Path("results") / loaded.name / scale
    if out.exists() and not out.is_dir():
        fail(f"--out {str(out)!r} is a file; allowed: a directory (new or existing)")
    if dry_run:
        typer.echo(runner.format_plan(chosen, runner.plan(chosen, out), out))
        return
    enable_compilation_cache(cache_dir)
    echo = lambda line: typer.echo(line, err=True)  # noqa: E731
    try:
        summary = runner.run_scale(chosen, out, echo)
    except KeyboardInterrupt:
        typer.echo("interrupted: the runs written so far are kept; run the same command again "
                   "to resume", err=True)
        raise typer.Exit(130)
    typer.echo(f"summary: {summary.line()}; results: {out / 'runs.csv'} and "
               f"{out / 'metrics.csv'}")
    raise typer.Exit(summary.exit_code)


def _default_report_dir(results_dir: Path) -> Path:
    """reports/<results path without a leading 'results', joined by '-'>."""
    parts = list(results_dir.parts)
    if parts and parts[0] == "results":
        parts = parts[1:]
    name = "-".join(p for p in parts if p not in ("", ".", "..", "/")) or "results"
    return Path("reports") / name


def _results_dir(path: Path) -> None:
    if not path.exists():
        fail(f"results directory {str(path)!r} does not exist; allowed: a directory written by "
             "`vebench run` or `vebench train`")
    if not path.is_dir():
        fail(f"{str(path)!r} is a file; allowed: a results directory")


@app.command("report")
def report_cli(
    results_dir: Annotated[Path, typer.Argument(help="results directory (every store below it "
                                                      "is read)")],
    out: Annotated[Optional[Path], typer.Option(help="report directory (default reports/NAME)")] = None,
) -> None:
    """Write the report of RESULTS_DIR: figures (PNG), tables (CSV, Markdown), one HTML page."""
    _results_dir(results_dir)
    out = out if out is not None else _default_report_dir(results_dir)
    if out.exists() and not out.is_dir():
        fail(f"--out {str(out)!r} is a file; allowed: a directory (new or existing)")
    from vebench.report import data, write

    res = data.load(results_dir)
    rep = write.build(res, str(results_dir))
    page = write.write(rep, out)
    typer.echo(f"{len(res.runs)} runs from {len(res.stores)} result stores; "
               f"{len(rep.figures)} figures, {len(rep.tables)} tables")
    for line in rep.missing:
        typer.echo(f"missing: {line}")
    claims = rep.tables.get("claims")
    if claims is not None:
        for row in claims[0].itertuples():
            typer.echo(f"claim {row.claim} ({row.score}): {row.verdict} ({row.cells})")
    typer.echo(f"report: {page}")


@app.command("time-table")
def time_table_cli(
    results_dir: Annotated[Path, typer.Argument(help="results directory")],
    compare_paper: Annotated[bool, typer.Option("--compare-paper", help="the paper's A100 "
                                                "figures beside the measured ones")] = False,
    csv: Annotated[Optional[Path], typer.Option(help="CSV file (default reports/NAME/time_table.csv)")] = None,
) -> None:
    """The computation-time table: environment x method rows, H columns, ratio to H = 0."""
    _results_dir(results_dir)
    csv = csv if csv is not None else _default_report_dir(results_dir) / "time_table.csv"
    if csv.is_dir():
        fail(f"--csv {str(csv)!r} is a directory; allowed: a file path")
    from vebench.report import data, timetable, write

    res = data.load(results_dir)
    table = timetable.measured(data.per_run(res)) if not res.empty else None
    if table is None or table.empty:
        typer.echo(f"no timed runs in {results_dir}: run `vebench run SUITE --scale SCALE --out "
                   f"{results_dir}` first; nothing written")
        return
    if compare_paper:
        table = timetable.with_paper(table)
    typer.echo(timetable.markdown(table, compare_paper))
    write.write_table(table, csv)
    typer.echo(f"csv: {csv}")

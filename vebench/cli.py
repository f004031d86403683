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
    agent: Annotated[str, typer.Option(help="sac or ddpg")] = "sac",
    expansion: Annotated[str, typer.Option(help="none, critic (CE), actor (AE) or retrace")] = "none",
    model: Annotated[str, typer.Option(help="none, oracle or learned (for critic/actor)")] = "none",
    horizon: Annotated[int, typer.Option(help="rollout horizon H >= 0")] = 0,
    particles: Annotated[int, typer.Option(help="targets averaged per sample, >= 1")] = 1,
    seeds: Annotated[str, typer.Option(help="e.g. 0,1,2 or 0-3; run as one vmapped program")] = "0",
    steps: Annotated[Optional[int], typer.Option(help="real agent steps (default: the env's budget)")] = None,
    evals: Annotated[int, typer.Option(help="evaluation points over the run")] = 10,
    backend: Annotated[Optional[str], typer.Option(help="physics backend (default: the env's)")] = None,
    out: Annotated[Path, typer.Option(help="results directory")] = Path("results"),
    cache_dir: Annotated[Optional[Path], typer.Option(help="JAX compilation cache")] = DEFAULT_CACHE,
) -> None:
    """Train one configuration for the given seeds and record every run in OUT."""
    try:
        seed_list = parse_seeds(seeds)
        spec = RunSpec(env=env, agent=agent, expansion=expansion, model=model, horizon=horizon,
                       particles=particles, steps=steps, evals=evals, backend=backend).resolve()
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
               f"({spec.backend}) for {spec.steps} steps, seeds {seed_list}", err=True)
    rows = train_and_record(spec, seed_list, out, progress)
    for row in rows:
        detail = row["error"].splitlines()[0] if row["status"] == "failed" else \
            f"final return {row['final_return']:.1f}"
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
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print the plan, write nothing")] = False,
    cache_dir: Annotated[Optional[Path], typer.Option(help="JAX compilation cache")] = DEFAULT_CACHE,
) -> None:
    """Run every run of SUITE at SCALE not yet done in OUT (run again to resume).

    Exit status: 0 if no run failed, 1 if any failed, 2 for bad input (nothing written).
    """
    from vebench import runner, suite as suites

    try:
        loaded = suites.load(suite)
        chosen = loaded.scale(scale)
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

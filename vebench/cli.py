"""The `vebench` command line (Typer). Each command parses, validates, then calls a plain function.

Bad input exits with status 2 and one line on stderr naming the bad value and what is allowed,
before anything is written.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from vebench import interrupts, outputs
from vebench.spec import RunSpec, SpecError, parse_seeds

app = typer.Typer(
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Benchmark suite for value expansion methods in model-based RL.",
)

_LOADED = time.perf_counter()
DEFAULT_CACHE = Path(
    os.environ.get("VEBENCH_JAX_CACHE", Path.home() / ".cache" / "vebench" / "jax")
)


def fail(message: str) -> None:
    """Print one error line and exit with status 2."""
    typer.echo(f"vebench: error: {message}", err=True)
    raise typer.Exit(2)


def check_output(path: Path, option: str, needed_bytes: int = 0, file: bool = False) -> None:
    """Refuse (exit 2, nothing written) an output location that cannot take the work."""
    try:
        (outputs.check_file if file else outputs.check_dir)(path, option, needed_bytes)
    except outputs.OutputError as exc:
        fail(str(exc))


def write_failed(exc: OSError) -> None:
    """A write that failed after the checks (e.g. a full disk): one line, exit status 3."""
    typer.echo(
        f"vebench: write error: {exc}; the results written before are intact, run the "
        "same command again once the cause is fixed",
        err=True,
    )
    raise typer.Exit(outputs.WRITE_ERROR_EXIT)


def process_age_s() -> float:
    """Seconds since this process started (Linux /proc; elsewhere since this module loaded),
    so that start-up figures count the interpreter's and the imports' time."""
    try:
        ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return uptime - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - _LOADED


def prepare_jax(cache_dir: Path | None) -> None:
    """What every process that trains does before JAX starts: XLA's threads for the cores it
    may use (`vebench.placement`), then JAX's persistent compilation cache in `cache_dir`
    (compiling a run takes tens of seconds on CPU; None: no cache)."""
    from vebench import placement

    placement.use_one_thread_on_one_core()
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
    env: Annotated[
        str, typer.Option(help="inverted_pendulum, cartpole_swingup, hopper, walker2d, halfcheetah")
    ] = "inverted_pendulum",
    variant: Annotated[
        str, typer.Option(help="paper (the authors' environments) or brax (Brax 0.14's)")
    ] = "paper",
    agent: Annotated[str, typer.Option(help="sac or ddpg")] = "sac",
    expansion: Annotated[
        str, typer.Option(help="none, critic (CE), actor (AE) or retrace")
    ] = "none",
    model: Annotated[str, typer.Option(help="none, oracle or learned (for critic/actor)")] = "none",
    horizon: Annotated[int, typer.Option(help="rollout horizon H >= 0")] = 0,
    particles: Annotated[int, typer.Option(help="targets averaged per sample, >= 1")] = 1,
    seeds: Annotated[str, typer.Option(help="e.g. 0,1,2 or 0-3; run as one vmapped program")] = "0",
    steps: Annotated[
        int | None, typer.Option(help="real agent steps (default: the env's budget)")
    ] = None,
    evals: Annotated[int, typer.Option(help="evaluation points over the run")] = 10,
    backend: Annotated[
        str | None, typer.Option(help="physics backend (default: the env's)")
    ] = None,
    model_schedule: Annotated[
        str, typer.Option(help="learned model's training: paper or cpu")
    ] = "paper",
    out: Annotated[Path, typer.Option(help="results directory")] = Path("results"),
    cache_dir: Annotated[Path | None, typer.Option(help="JAX compilation cache")] = DEFAULT_CACHE,
) -> None:
    """Train one configuration for the given seeds and record every run in OUT."""
    try:
        seed_list = parse_seeds(seeds)
        spec = RunSpec(
            env=env,
            variant=variant,
            agent=agent,
            expansion=expansion,
            model=model,
            horizon=horizon,
            particles=particles,
            steps=steps,
            evals=evals,
            backend=backend,
            model_schedule=model_schedule,
        ).resolve()
    except SpecError as exc:
        fail(str(exc))
    from vebench import results

    check_output(out, "--out", results.estimated_bytes(spec, len(seed_list)))
    prepare_jax(cache_dir)
    from vebench.experiment import train_and_record

    def progress(i: int, row: dict) -> None:
        returns = ", ".join(f"{r:.1f}" for r in row["eval_return"])
        typer.echo(
            f"  interval {i + 1}/{spec.evals}: env steps {int(row['env_steps'][0])}, "
            f"eval return [{returns}], {row['time_train_s'][0]:.1f}s",
            err=True,
        )

    typer.echo(
        f"training {spec.method} H={spec.horizon} P={spec.particles} on {spec.env} "
        f"({spec.variant}, {spec.backend}) for {spec.steps} steps, seeds {seed_list}",
        err=True,
    )
    started = process_age_s()
    kept = f"nothing of this run was recorded in {out}; run the same command again to train it"
    with interrupts.interruptible(kept):
        try:
            rows = train_and_record(spec, seed_list, out, progress)
        except outputs.WriteError as exc:
            write_failed(exc)
    for row in rows:
        detail = (
            row["error"].splitlines()[0]
            if row["status"] == "failed"
            else f"final return {row['final_return']:.1f}"
        )
        if row.get("diverged_at_step") is not None:
            detail += f", diverged at step {row['diverged_at_step']}"
        typer.echo(
            f"run {row['run_id']} seed {row['seed']}: {row['status']}, {detail}, "
            f"wall {row['wall_s']:.0f}s"
        )
    if rows and rows[0].get("first_update_s") is not None:
        typer.echo(
            f"first update {started + rows[0]['first_update_s']:.1f}s after the command started "
            f"(compile {rows[0]['compile_s']:.1f}s)"
        )
    typer.echo(f"results: {out / 'runs.csv'} and {out / 'metrics.csv'}")
    if any(r["status"] == "failed" for r in rows):
        sys.exit(1)


@app.command("list")
def list_cli(
    suite: Annotated[str | None, typer.Argument(help="one suite (default: all in suites/)")] = None,
) -> None:
    """Show the suites, their scales, seed groups, runs and a cost estimate."""
    from vebench import suite as suites

    try:
        loaded = [suites.load(suite)] if suite else suites.load_all()
    except suites.SuiteError as exc:
        fail(str(exc))
    typer.echo(
        "cost: the sample-steps the updates evaluate, summed over runs: updates x batch "
        "x (1 + H x P), in units of 1e9; a relative measure (simulator steps and AE's "
        "backward pass cost more than it counts)"
    )
    typer.echo(f"{'suite / scale':<24}{'groups':>7}{'runs':>7}{'env steps':>14}{'cost':>10}")
    for s in loaded:
        typer.echo(f"{s.name}: {s.description}")
        for name, scale in s.scales.items():
            typer.echo(
                f"  {name:<22}{len(scale.groups):>7}{scale.runs:>7}"
                f"{scale.env_steps:>14,}{scale.cost / 1e9:>10.3g}  {scale.description}"
            )


def chosen_plan(
    suite: str, scale: str, only: list[str] | None, seeds: str | None, seeds_apart: bool = False
):
    """(suite, scale) as `run` and `time` select them: the suite's scale, its `--only` groups,
    `--seeds` in place of the scale's, each seed a group of its own with `seeds_apart`; bad
    input exits 2 naming the option."""
    from vebench import suite as suites

    try:
        loaded = suites.load(suite)
        chosen = loaded.scale(scale)
        if only:
            chosen = chosen.only(suites.parse_only(only))
    except suites.SuiteError as exc:
        fail(str(exc))
    if seeds is not None:
        try:
            chosen = chosen.with_seeds(tuple(parse_seeds(seeds)))
        except SpecError as exc:
            fail(f"--seeds: {exc}")
    if seeds_apart:
        chosen = chosen.seeds_apart()
    return loaded, chosen


_DURATION = re.compile(r"(?:(\d+)h)?(?:(\d+)m)?(?:(\d+)s)?")


def parse_duration(text: str) -> int:
    """Seconds of a duration written as seconds (5400) or with units h, m, s in that order
    (90m, 2h, 2h30m, 1h5m30s); ValueError for anything else, and for no time at all."""
    text = text.strip()
    if text.isdigit():
        seconds = int(text)
    else:
        match = _DURATION.fullmatch(text)
        if match is None or not any(match.groups()):
            raise ValueError(text)
        h, m, sec = (int(g or 0) for g in match.groups())
        seconds = 3600 * h + 60 * m + sec
    if seconds <= 0:
        raise ValueError(text)
    return seconds


@app.command("run")
def run_cli(
    suite: Annotated[str, typer.Argument(help="a suite name (see `vebench list`) or a .toml path")],
    scale: Annotated[str, typer.Option(help="smoke, cpu or paper")],
    out: Annotated[
        Path | None, typer.Option(help="results directory (default results/SUITE/SCALE)")
    ] = None,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="keep the seed groups whose FIELD is one of the values, e.g. env=hopper or "
            "expansion=none,retrace (repeatable; all must match)"
        ),
    ] = None,
    seeds: Annotated[
        str | None,
        typer.Option(
            help="the seeds of every group instead of the scale's, e.g. 0-9 to add seeds 3-9 "
            "beside a scale's 0-2 (those done stay done)"
        ),
    ] = None,
    seeds_apart: Annotated[
        bool,
        typer.Option(
            "--seeds-apart",
            help="train each seed as a program of its own, so that --jobs N trains a group's "
            "seeds at once (their numbers are a one-seed program's; see program_seeds)",
        ),
    ] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="print the plan, write nothing")
    ] = False,
    jobs: Annotated[
        int | None,
        typer.Option(
            help="seed groups trained at once, each in its own process (default: the cores, "
            "as far as the memory holds them)"
        ),
    ] = None,
    pin_workers: Annotated[
        bool,
        typer.Option(
            "--pin-workers",
            help="give each --jobs worker a slice of the cores of its own (1.3x the throughput "
            "of two workers on 2 cores; a pinned worker's numbers are those of a process of "
            "its cores, not those of --jobs 1: see vebench/placement.py)",
        ),
    ] = False,
    cache_dir: Annotated[Path | None, typer.Option(help="JAX compilation cache")] = DEFAULT_CACHE,
    checkpoint_every: Annotated[
        int,
        typer.Option(
            help="log intervals between mid-run checkpoints (0: only at a scheduler's signal, "
            "Ctrl-C or SIGTERM)"
        ),
    ] = 2,  # vebench.group.CHECKPOINT_EVERY (not imported: the CLI starts without pandas)
    stop_after: Annotated[
        str | None,
        typer.Option(
            help="stop within this time (e.g. 2h30m, 90m, 5400s): no log interval starts that, "
            "as long as the group's last, would end later, and one still running then is "
            "interrupted as by SIGTERM; the last completed interval of each group is kept "
            "and the same command resumes (exit status 75 if runs are left)"
        ),
    ] = None,
    executor: Annotated[
        str, typer.Option(help="local (this machine) or slurm (one job per seed group)")
    ] = "local",
    partition: Annotated[str | None, typer.Option(help="slurm: the partition")] = None,
    gpus_per_job: Annotated[int, typer.Option(help="slurm: GPUs of each job")] = 0,
    cpus_per_job: Annotated[int | None, typer.Option(help="slurm: CPU cores of each job")] = None,
    mem_gb: Annotated[
        int | None, typer.Option(help="slurm: memory of each job (default: the estimate)")
    ] = None,
    max_jobs_in_flight: Annotated[
        int, typer.Option(help="slurm: jobs of the array running at once")
    ] = 64,
    time_limit: Annotated[int, typer.Option(help="slurm: minutes per job before requeue")] = 1440,
    signal_delay: Annotated[
        int,
        typer.Option(
            help="slurm: seconds before the limit the job is told to checkpoint (it saves its "
            "last completed interval at once; enough to write one checkpoint)"
        ),
    ] = 90,
    wait: Annotated[
        bool, typer.Option("--wait", help="slurm: wait for the jobs, then print the summary")
    ] = False,
) -> None:
    """Run every run of SUITE at SCALE not yet done in OUT (run again to resume).

    --only runs part of a scale (one environment, some methods, a cluster node's share); the
    rest can be run later into the same OUT, also at the same time, from other processes or
    nodes. --executor slurm submits one Slurm job per seed group instead (`vebench status OUT`
    shows them); running the command again submits only what is neither done nor queued.

    Exit status: 0 if no run failed, 1 if any failed, 2 for bad input (nothing written), 75
    if --stop-after stopped groups with their checkpoints kept, 143 if it had to interrupt an
    interval (its group's last completed interval kept).
    """
    from vebench import runner

    started = time.time()
    stop_at = None
    if stop_after is not None:
        try:
            stop_at = started + parse_duration(stop_after)
        except ValueError:
            fail(
                f"bad --stop-after {stop_after!r}; allowed: a duration above 0, in seconds "
                "(5400) or with units h, m, s in that order (90m, 2h30m, 1h5m30s)"
            )
    loaded, chosen = chosen_plan(suite, scale, only, seeds, seeds_apart)
    if jobs is not None and not 1 <= jobs <= runner.MAX_JOBS:
        fail(f"bad --jobs {jobs}; allowed: an integer from 1 to {runner.MAX_JOBS}")
    check_slurm_options(executor, locals())
    if checkpoint_every < 0:
        fail(f"bad --checkpoint-every {checkpoint_every}; allowed: 0 or more intervals")
    if executor == "slurm" and jobs is not None:
        fail("--jobs is for --executor local; allowed with slurm: --max-jobs-in-flight")
    if executor == "slurm" and pin_workers:
        fail("--pin-workers is for --executor local; with slurm: --cpus-per-job")
    if executor == "slurm" and stop_after is not None:
        fail("--stop-after is for --executor local; with slurm: --time-limit (per job)")
    if executor == "slurm":
        from vebench import slurm

        try:
            slurm.require_submitit()
        except slurm.SlurmUnavailable as exc:
            fail(str(exc))
    out = out if out is not None else Path("results") / loaded.name / scale
    from vebench import results

    store = results.read_store(out)
    plans = runner.plan(chosen, out, store)
    needed = sum(results.estimated_bytes(p.group.spec, len(p.todo)) for p in plans)
    check_output(out, "--out", needed)
    if dry_run:
        typer.echo(runner.format_plan(chosen, plans, out))
        return
    source = str(Path(suite).resolve()) if suite.endswith(".toml") else suite
    if executor == "slurm":
        _submit(chosen, out, source, locals())
        return
    prepare_jax(cache_dir)
    echo = lambda line: typer.echo(line, err=True)  # noqa: E731
    jobs = runner.default_jobs(plans) if jobs is None else jobs
    kept = "the runs written so far are kept; run the same command again to resume"
    with interrupts.interruptible(kept):
        limit = None
        if stop_at is not None:
            limit = interrupts.terminate_at(
                stop_at, f"vebench: --stop-after {stop_after} reached inside an interval: stopping"
            )
        try:
            summary = runner.run_scale(
                chosen,
                out,
                echo,
                store,
                jobs=jobs,
                pin_workers=pin_workers,
                cache_dir=cache_dir,
                checkpoint_every=checkpoint_every,
                suite_source=source,
                stop_at=stop_at,
            )
        except outputs.WriteError as exc:
            write_failed(exc)
        finally:
            if limit is not None:
                limit.cancel()
    typer.echo(f"summary: {summary.line()}; results: {out / 'runs.csv'} and {out / 'metrics.csv'}")
    raise typer.Exit(summary.exit_code)


SLURM_ONLY = ("partition", "gpus_per_job", "cpus_per_job", "mem_gb", "wait")
SLURM_DEFAULTS = {"max_jobs_in_flight": 64, "time_limit": 1440, "signal_delay": 90}


def check_slurm_options(executor: str, given: dict) -> None:
    """Refuse (exit 2) a bad --executor, a Slurm option without --executor slurm, and bad
    Slurm values. `given`: the `run` command's options by parameter name."""
    if executor not in ("local", "slurm"):
        fail(f"bad --executor {executor!r}; allowed: local, slurm")
    if executor == "local":
        for name in SLURM_ONLY:
            if given[name] not in (None, 0, False):
                fail(f"--{name.replace('_', '-')} needs --executor slurm")
        for name, default in SLURM_DEFAULTS.items():
            if given[name] != default:
                fail(f"--{name.replace('_', '-')} needs --executor slurm")
        return
    for name, low in (
        ("gpus_per_job", 0),
        ("cpus_per_job", 1),
        ("mem_gb", 1),
        ("max_jobs_in_flight", 1),
        ("time_limit", 1),
        ("signal_delay", 0),
    ):
        value, option = given[name], "--" + name.replace("_", "-")
        if value is not None and value < low:
            fail(f"bad {option} {value}; allowed: an integer of at least {low}")


def _submit(scale, out: Path, source: str, given: dict) -> None:
    """`vebench run --executor slurm`: submit, report, and with --wait wait and summarise."""
    from vebench import slurm

    options = slurm.SlurmOptions(
        partition=given["partition"],
        gpus_per_job=given["gpus_per_job"],
        cpus_per_job=given["cpus_per_job"],
        max_jobs_in_flight=given["max_jobs_in_flight"],
        time_limit_min=given["time_limit"],
        signal_delay_s=given["signal_delay"],
        mem_gb=given["mem_gb"],
        checkpoint_every=given["checkpoint_every"],
        cache_dir=str(Path(given["cache_dir"]).resolve()) if given["cache_dir"] else None,
    )
    tags = {"suite": scale.suite, "scale": scale.name, "suite_source": source}
    echo = lambda line: typer.echo(line, err=True)  # noqa: E731
    try:
        sub = slurm.submit_scale(scale, out, options, echo, tags)
    except outputs.WriteError as exc:
        write_failed(exc)
    except subprocess.CalledProcessError as exc:
        typer.echo(f"vebench: error: sbatch failed: {exc.stderr or exc}", err=True)
        raise typer.Exit(1) from None
    ids = sorted({jid.split("_")[0] for _, jid in sub.submitted})
    typer.echo(
        f"suite {scale.suite}, scale {scale.name}: {len(scale.groups)} seed groups; "
        f"{sub.done} done, {len(sub.running_elsewhere)} training elsewhere, "
        f"{len(sub.queued)} already queued or running, {len(sub.submitted)} submitted"
        + (f" (job array {', '.join(ids)})" if ids else ""),
        err=True,
    )
    for g, jid, state in sub.queued:
        echo(f"  {g.label}: Slurm job {jid} is {state}; not submitted again")
    if not given["wait"]:
        typer.echo(f"status: vebench status {out}")
        return
    jobs = sub.submitted + [(g, jid) for g, jid, _ in sub.queued]
    with interrupts.interruptible(f"the jobs go on in Slurm; see them with `vebench status {out}`"):
        final = slurm.wait(jobs, echo)
    from vebench import results, runner

    plans = runner.plan(scale, out, results.read_store(out))
    missing = sum(len(p.todo) for p in plans)
    failed = [jid for jid, state in final.items() if state != "COMPLETED"]
    typer.echo(
        f"summary: {scale.runs - missing} of {scale.runs} runs done, {missing} not; "
        f"jobs: {len(final) - len(failed)} completed"
        + (f", {len(failed)} not ({', '.join(sorted(failed))})" if failed else "")
        + f"; status: vebench status {out}"
    )
    raise typer.Exit(1 if missing or failed else 0)


REPORT_BYTES = 20_000_000  # a report of the full grid: about 40 PNG figures and its tables


def _default_report_dir(results_dir: Path) -> Path:
    """reports/<results path without a leading 'results', joined by '-'>."""
    parts = list(results_dir.parts)
    if parts and parts[0] == "results":
        parts = parts[1:]
    name = "-".join(p for p in parts if p not in ("", ".", "..", "/")) or "results"
    return Path("reports") / name


def _results_dir(path: Path) -> None:
    if not path.exists():
        fail(
            f"results directory {str(path)!r} does not exist; allowed: a directory written by "
            "`vebench run` or `vebench train`"
        )
    if not path.is_dir():
        fail(f"{str(path)!r} is a file; allowed: a results directory")


@app.command("report")
def report_cli(
    results_dir: Annotated[
        Path, typer.Argument(help="results directory (every store below it is read)")
    ],
    out: Annotated[
        Path | None, typer.Option(help="report directory (default reports/NAME)")
    ] = None,
    readme: Annotated[
        Path | None,
        typer.Option(
            help="also rewrite this README's results block (claims table, main figure) from "
            "the report; --out must then be relative to the README's folder"
        ),
    ] = None,
) -> None:
    """Write the report of RESULTS_DIR: figures (PNG), tables (CSV, Markdown), one HTML page."""
    _results_dir(results_dir)
    out = out if out is not None else _default_report_dir(results_dir)
    check_output(out, "--out", REPORT_BYTES)
    from vebench.report import data, write
    from vebench.report import readme as readme_block

    if readme is not None:
        try:
            readme_block.current_block(readme.read_text())
        except OSError as exc:
            fail(f"--readme {str(readme)!r}: {exc.strerror}; allowed: a readable README file")
        except readme_block.ReadmeError as exc:
            fail(f"--readme {str(readme)!r}: {exc}")
        check_output(readme, "--readme", 100_000, file=True)

    res = data.load(results_dir)
    rep = write.build(res, str(results_dir))
    try:
        page = write.write(rep, out)
    except outputs.WriteError as exc:
        write_failed(exc)
    typer.echo(
        f"{len(res.runs)} runs from {len(res.stores)} result stores; "
        f"{len(rep.figures)} figures, {len(rep.tables)} tables"
    )
    for line in rep.missing:
        typer.echo(f"missing: {line}")
    claims = rep.tables.get("claims")
    if claims is not None:
        for row in claims[0].itertuples():
            head = f"claim {row.claim} ({row.score}): {row.verdict}"
            if row.cells == "0":
                typer.echo(f"{head}: {row.reason}")
            else:
                # A timing's n counts measurements (or programs), not seeds.
                unit = "timings" if row.score == "training time" else "seeds"
                typer.echo(
                    f"{head}, n = {row.n} {unit} ({row.cells}; {row.diverged} diverged runs): "
                    f"{row.reason}"
                )
    if readme is not None:
        from vebench import results

        relative = Path(os.path.relpath(out, readme.parent))
        text = readme_block.updated(readme.read_text(), relative, readme.parent)
        try:
            results.atomic_write(readme, text)
        except outputs.WriteError as exc:
            write_failed(exc)
        typer.echo(f"README results block: {readme}")
    typer.echo(f"report: {page}")


@app.command("time-table")
def time_table_cli(
    results_dir: Annotated[Path, typer.Argument(help="results directory")],
    compare_paper: Annotated[
        bool,
        typer.Option("--compare-paper", help="the paper's A100 figures beside the measured ones"),
    ] = False,
    csv: Annotated[
        Path | None, typer.Option(help="CSV file (default reports/NAME/time_table.csv)")
    ] = None,
) -> None:
    """The computation-time table: environment x method rows, H columns, ratio to H = 0."""
    _results_dir(results_dir)
    csv = csv if csv is not None else _default_report_dir(results_dir) / "time_table.csv"
    check_output(csv, "--csv", file=True)
    from vebench.report import data, timetable, write

    res = data.load(results_dir)
    tables = {}
    if not res.empty:
        tables[csv] = (timetable.NOTE, timetable.measured(data.per_run(res)))
    if not res.timings.empty:
        timed_csv = csv.with_name(csv.stem + "_timed" + csv.suffix)
        tables[timed_csv] = (timetable.TIMED_NOTE, timetable.timed(res.timings))
    tables = {path: (note, t) for path, (note, t) in tables.items() if not t.empty}
    if not tables:
        typer.echo(
            f"no timed runs in {results_dir}: run `vebench run SUITE --scale SCALE --out "
            f"{results_dir}` (or `vebench time`) first; nothing written"
        )
        return
    for path, (note, table) in tables.items():
        if compare_paper:
            table = timetable.with_paper(table)
        typer.echo(timetable.markdown(table, compare_paper, note) + "\n")
        try:
            write.write_table(table, path)
        except outputs.WriteError as exc:
            write_failed(exc)
        typer.echo(f"csv: {path}")


@app.command("time")
def time_cli(
    suite: Annotated[str, typer.Argument(help="a suite name (see `vebench list`) or a .toml path")],
    scale: Annotated[str, typer.Option(help="smoke, cpu or paper")],
    out: Annotated[
        Path | None,
        typer.Option(help="results directory the timings go in (default results/SUITE/SCALE)"),
    ] = None,
    only: Annotated[
        list[str] | None,
        typer.Option(help="keep the seed groups whose FIELD is one of the values (as for run)"),
    ] = None,
    seeds: Annotated[
        str | None, typer.Option(help="the seeds of every group instead of the scale's")
    ] = None,
    rounds: Annotated[int, typer.Option(help="rounds of bursts; a part's cost is the median")] = 3,
    burst: Annotated[float, typer.Option(help="seconds of one timed burst of a part")] = 2.0,
    cache_dir: Annotated[Path | None, typer.Option(help="JAX compilation cache")] = DEFAULT_CACHE,
) -> None:
    """Measure how long each seed group of SUITE at SCALE would train on this machine, without
    training it: short interleaved bursts of each group's parts (`vebench.timing`), so every
    group sees the same host load. Writes OUT/timings/SUITE-SCALE-STAMP-PID.csv after every
    round; `vebench report` and `vebench time-table` show them beside the full runs' walls.

    Exit status: 0, or 2 for bad input, or for a plan whose compiled programs would pass the
    kernel's memory-map limit (nothing written).
    """
    loaded, chosen = chosen_plan(suite, scale, only, seeds)
    if not 1 <= rounds <= 100:
        fail(f"bad --rounds {rounds}; allowed: an integer from 1 to 100")
    if not 0.05 <= burst <= 600:
        fail(f"bad --burst {burst}; allowed: seconds from 0.05 to 600")
    out = out if out is not None else Path("results") / loaded.name / scale
    check_output(out, "--out", 100_000)
    import datetime

    from vebench import results, timing

    prepare_jax(cache_dir)
    stamp = datetime.datetime.now(datetime.UTC)
    path = timing.timings_path(
        out, loaded.name, scale, stamp.strftime("%Y%m%dT%H%M%SZ"), os.getpid()
    )
    tags = {"suite": loaded.name, "scale": scale}
    prov = results.provenance()
    measured_at = stamp.isoformat(timespec="seconds").replace("+00:00", "Z")
    echo = lambda line: typer.echo(line, err=True)  # noqa: E731
    on_round = lambda timers, r: timing.write_timings(  # noqa: E731
        path, timers, tags, prov, measured_at
    )
    with interrupts.interruptible("the rounds finished so far are in the timings file"):
        try:
            timers = timing.measure(
                list(chosen.groups), echo, rounds=rounds, burst_s=burst, on_round=on_round
            )
        except timing.MapLimitError as exc:
            fail(str(exc))
        except outputs.WriteError as exc:
            write_failed(exc)
    typer.echo(timing.format_timings(timers))
    typer.echo(f"timings: {path}")


@app.command("status")
def status_cli(
    results_dir: Annotated[Path, typer.Argument(help="results directory")],
) -> None:
    """Per suite and scale, the runs complete / diverged / running / queued / failed / missing
    in RESULTS_DIR: from the store, the group claims of live writers and, for Slurm jobs it
    submitted, the scheduler (job id and log of each failed job); then the parked checkpoints
    (`vebench park`) of groups not yet recorded."""
    _results_dir(results_dir)
    from vebench import parking, results, status

    statuses, note = status.store_status(results_dir)
    damaged = len(results.read_store(results_dir).damaged)
    typer.echo(status.format_status(results_dir, statuses, note, damaged))
    for line in parking.waiting(results_dir):
        typer.echo(line)


@app.command("park")
def park_cli(
    results_dir: Annotated[Path, typer.Argument(help="results store")],
) -> None:
    """Copy the newest mid-run checkpoint of every unfinished group of RESULTS_DIR into
    RESULTS_DIR/checkpoints/, which is not machine-local scratch: commit it, and `vebench run`
    on a clone resumes those groups instead of starting over. Removes the parked checkpoints
    of groups now recorded."""
    _results_dir(results_dir)
    check_output(results_dir, "RESULTS_DIR")
    from vebench import parking

    try:
        parked, removed = parking.park(results_dir)
    except OSError as exc:
        write_failed(exc)
    for p in parked:
        typer.echo(p.line("parked"))
    for label in removed:
        typer.echo(f"removed the parked checkpoint of {label}: its runs are recorded")
    kept = sorted((results_dir / parking.PARKED).glob("[!.]*"))
    typer.echo(f"{len(parked)} parked now, {len(kept)} in {results_dir / parking.PARKED}")


@app.command("unpark")
def unpark_cli(
    results_dir: Annotated[Path, typer.Argument(help="results store")],
) -> None:
    """Copy the parked checkpoints of RESULTS_DIR/checkpoints/ into its machine-local
    RESULTS_DIR/.work/ where they are newer than the checkpoint there. `vebench run` does this
    itself; this is for a run of a vebench version from before parking, or by hand."""
    _results_dir(results_dir)
    check_output(results_dir, "RESULTS_DIR")
    from vebench import parking

    try:
        restored = parking.unpark(results_dir)
    except OSError as exc:
        write_failed(exc)
    for p in restored:
        typer.echo(p.line("unparked"))
    typer.echo(f"{len(restored)} checkpoints copied into {results_dir / '.work'}")


@app.command("verify")
def verify_cli(
    results_dir: Annotated[Path, typer.Argument(help="results directory (every store below it)")],
) -> None:
    """Check every run of the stores under RESULTS_DIR against its metrics file.

    Exit status: 0 if every run passes, 1 if any is damaged (it is left out of reports and
    trained again by the next `vebench run` of its suite).
    """
    _results_dir(results_dir)
    from vebench import results
    from vebench.report.data import find_stores

    damaged = 0
    for store in find_stores(results_dir):
        contents = results.read_store(store)
        damaged += len(contents.damaged)
        typer.echo(f"{store}: {len(contents.rows)} runs pass, {len(contents.damaged)} damaged")
        for damage in contents.damaged:
            typer.echo(f"  {damage.line()}")
    raise typer.Exit(1 if damaged else 0)


def run() -> None:
    """The `vebench` executable: the Typer app, with Click's usage errors (a bad option value,
    a missing option) as the one line and exit status 2 of every other bad input."""
    # Typer 0.29 vendors Click; its exception classes are not exported under a public name.
    from typer._click.exceptions import UsageError

    command = typer.main.get_command(app)
    try:
        code = command.main(prog_name="vebench", standalone_mode=False)
    except UsageError as exc:
        message = " ".join(exc.format_message().split())
        typer.echo(f"vebench: error: {message}", err=True)
        sys.exit(2)
    except typer.Abort:
        typer.echo("interrupted (SIGINT)", err=True)
        sys.exit(130)
    sys.exit(code or 0)

"""The suite runner: plan a scale against a results directory, train what is missing, report.

A run counts as done when its row is in DIR with status 'complete' or 'diverged' (a diverged run
is a result); a 'failed' run is trained again. Resume is running the same command again.

A seed's numbers depend on the seeds vmapped beside it (XLA CPU compiles a different program
for a different number of seeds; measured: seed 1 alone and seed 1 of [0, 1, 2] differ in the
low digits of every loss). So a group is always trained with all its seeds: a partially done
group (a kill between the writes of its runs, or a suite whose seed list grew) is trained in
full into DIR/.staging/, and only its missing runs are copied into DIR, byte for byte. Its done
runs are never rewritten. The numbers of every run then equal those of an uninterrupted run.
One runner at a time per DIR (DIR/.staging is its scratch space, cleared when it starts).
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from collections.abc import Callable
from pathlib import Path

from vebench import results
from vebench.suite import Scale, SeedGroup

DONE = ("complete", "diverged")


@dataclasses.dataclass(frozen=True)
class GroupPlan:
    """A seed group and, for DIR, which of its seeds are done and which are to train."""

    group: SeedGroup
    done: tuple[int, ...]
    todo: tuple[int, ...]
    failed_before: tuple[int, ...]  # in `todo`: recorded as failed, trained again
    damaged: tuple[int, ...] = ()  # in `todo`: recorded but failing the store's check


@dataclasses.dataclass
class Summary:
    complete: int = 0
    diverged: int = 0
    failed: int = 0
    skipped: int = 0  # already done in DIR

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else 0

    def line(self) -> str:
        return (
            f"{self.complete} complete, {self.diverged} diverged, {self.failed} failed, "
            f"{self.skipped} skipped (already in DIR)"
        )


def plan(scale: Scale, out: Path, store: results.StoreContents | None = None) -> list[GroupPlan]:
    """Every group of `scale` with its done / to-train seeds in `out`; reads, writes nothing.
    A run whose files fail the store's check (`results.read_store`) is not done. `store`: the
    store's contents when the caller has read them already."""
    store = results.read_store(Path(out)) if store is None else store
    damaged = {d.run_id for d in store.damaged}
    plans = []
    for g in scale.groups:
        ids = dict(zip(g.seeds, g.run_ids(), strict=True))
        status = {s: store.rows.get(rid, {}).get("status") for s, rid in ids.items()}
        plans.append(
            GroupPlan(
                g,
                tuple(s for s in g.seeds if status[s] in DONE),
                tuple(s for s in g.seeds if status[s] not in DONE),
                tuple(s for s in g.seeds if status[s] == "failed"),
                tuple(s for s in g.seeds if ids[s] in damaged),
            )
        )
    return plans


def _seeds(seeds) -> str:
    seeds = list(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds)) or "-"


def format_plan(scale: Scale, plans: list[GroupPlan], out: Path) -> str:
    """The plan as text: one line per group, then the totals."""
    width = len(str(len(plans)))
    lines = [
        f"suite {scale.suite}, scale {scale.name}: {len(plans)} seed groups, "
        f"{scale.runs} runs, into {out}"
    ]
    for i, p in enumerate(plans, 1):
        state = "done" if not p.todo else f"train seeds {_seeds(p.todo)}"
        if p.todo and p.done:
            state += f" (done {_seeds(p.done)}; the group is trained in full)"
        if p.failed_before:
            state += f" (failed before: {_seeds(p.failed_before)})"
        if p.damaged:
            state += f" (damaged: {_seeds(p.damaged)}; retrained)"
        lines.append(
            f"  [{i:>{width}}/{len(plans)}] {p.group.label}, seeds {_seeds(p.group.seeds)}: {state}"
        )
    todo = sum(len(p.todo) for p in plans)
    lines.append(f"{scale.runs - todo} of {scale.runs} runs done, {todo} to train")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s" if m else f"{s}s"


def _train_group(p: GroupPlan, out: Path, on_interval, suite: str, scale: str) -> list[dict]:
    """Train `p`'s group; record its runs in `todo` in `out`, tagged with the suite and scale.
    Returns their rows."""
    from vebench.experiment import train_and_record

    g = p.group
    tags = {"suite": suite, "scale": scale}
    if not p.done:
        return train_and_record(g.spec, list(g.seeds), out, on_interval, tags)
    staging = out / ".staging" / g.run_ids()[0]
    shutil.rmtree(staging, ignore_errors=True)
    rows = train_and_record(g.spec, list(g.seeds), staging, on_interval, tags)
    keep = [r for r in rows if r["seed"] in p.todo]
    for row in keep:
        results.copy_run(staging, out, row["run_id"])
    results.consolidate(out)
    shutil.rmtree(staging, ignore_errors=True)
    return keep


def run_scale(
    scale: Scale,
    out: Path,
    echo: Callable[[str], None],
    store: results.StoreContents | None = None,
) -> Summary:
    """Train every run of `scale` not done in `out`, with progress through `echo`. `store`: the
    store's contents when the caller has read them already (each read checks every file)."""
    out = Path(out)
    shutil.rmtree(out / ".staging", ignore_errors=True)  # a killed runner's leftovers
    store = results.read_store(out) if store is None else store
    plans = plan(scale, out, store)
    summary = Summary(skipped=sum(len(p.done) for p in plans))
    total = sum(len(p.todo) for p in plans)
    todo = [(i, p) for i, p in enumerate(plans, 1) if p.todo]
    echo(
        f"suite {scale.suite}, scale {scale.name}: {scale.runs} runs in {len(plans)} seed "
        f"groups; {summary.skipped} done in {out}, {total} to train"
    )
    for damage in store.damaged:
        echo(f"  {damage.line()}: it is trained again if it belongs to this scale")
    t0, finished = time.perf_counter(), 0
    for i, p in todo:
        elapsed = time.perf_counter() - t0
        eta = _duration(elapsed / finished * (total - finished)) if finished else "-"
        echo(
            f"[runs {finished}/{total}] group {i}/{len(plans)}: {p.group.label}, seeds "
            f"{_seeds(p.todo)} | elapsed {_duration(elapsed)} | ETA {eta}"
        )

        def on_interval(k: int, row: dict, spec=p.group.spec) -> None:
            returns = ", ".join(f"{r:.1f}" for r in row["eval_return"])
            echo(
                f"  interval {k + 1}/{spec.evals}: env steps {int(row['env_steps'][0])}, "
                f"eval return [{returns}], {row['time_train_s'][0]:.1f}s"
            )

        for row in _train_group(p, out, on_interval, scale.suite, scale.name):
            setattr(summary, row["status"], getattr(summary, row["status"]) + 1)
            detail = (
                row["error"].splitlines()[0]
                if row["status"] == "failed"
                else f"final return {row['final_return']:.1f}"
            )
            echo(
                f"  run {row['run_id']} seed {row['seed']}: {row['status']}, {detail}, "
                f"wall {row['wall_s']:.0f}s"
            )
        finished += len(p.todo)
    if out.is_dir():
        results.consolidate(out)
    echo(f"[runs {finished}/{total}] finished in {_duration(time.perf_counter() - t0)}")
    return summary

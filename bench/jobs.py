"""Seed groups at once: `vebench run --jobs 2 --pin-workers` against one group at a time and
against two unpinned processes (what `--jobs 2` does without `--pin-workers`).

Two seed groups of the study's slowest kind on CPU (Cartpole SwingUp SAC-AE oracle, H = 5 and
10, one seed, 2,000 steps by default), each configuration into a fresh store with a warm
compilation cache:

- one at a time: `vebench run --jobs 1`;
- two unpinned: two `vebench run --jobs 1` processes at once, one group each (both may run on
  every core, XLA's default threads), as `--jobs 2`'s workers do;
- `--jobs 2 --pin-workers`: the runner's two workers, each on a slice of the cores of its own.

Prints the wall of each (start-up, compilation from the warm cache and training), each run's
training seconds (`train_s`: what a long run is made of) and the training throughput against one
at a time (runs at once x one at a time's mean `train_s` / the configuration's mean), and
whether every non-timing metric of every run is the same, bit for bit, as one at a time: the
unpinned ones are; pinned workers compute the numbers of a process of their cores
(`vebench.placement`). Writes bench/results/jobs.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

VEBENCH = str(Path(sys.executable).parent / "vebench")

SUITE = """
description = "two SAC-AE oracle groups on Cartpole SwingUp (bench of --jobs)"
seeds = 1
[fixed]
env = "cartpole_swingup"
agent = "sac"
steps = {steps}
evals = 2
eval_episodes = 2
profile_phases = false
[grid]
horizon = [5, 10]
[[methods]]
expansion = "actor"
model = "oracle"
[scales.smoke]
"""


def wall(commands: list[list[str]]) -> float:
    """Seconds from starting `commands` together to the last one's end (each must succeed)."""
    t0 = time.perf_counter()
    procs = [
        subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for c in commands
    ]
    for proc, command in zip(procs, commands, strict=True):
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(command)} failed:\n{err.decode()[-2000:]}")
    return time.perf_counter() - t0


def learning_metrics(store: Path) -> pd.DataFrame:
    """The store's metrics but the wall-clock and host ones, by (horizon, env step, metric)."""
    runs = pd.read_csv(store / "runs.csv")[["run_id", "horizon"]]
    metrics = pd.read_csv(store / "metrics.csv").merge(runs, on="run_id")
    keep = ~metrics.metric.str.startswith(("time_", "host_"))
    return metrics[keep].drop(columns="run_id").sort_values(["horizon", "env_step", "metric"])


def training_seconds(store: Path) -> list[float]:
    """Each run's `train_s` (the training loop, compilation and start-up excluded), by horizon."""
    return pd.read_csv(store / "runs.csv").sort_values("horizon").train_s.tolist()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench/results/jobs.json"))
    parser.add_argument("--steps", type=int, default=2000, help="environment steps per run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        suite = tmp / "jobs.toml"
        suite.write_text(SUITE.format(steps=args.steps))
        base = [VEBENCH, "run", str(suite), "--scale", "smoke", "--cache-dir", str(tmp / "c")]

        def run(out: str, *extra: str) -> list[str]:
            return [*base, "--out", str(tmp / out), *extra]

        # Fill the compilation cache for both placements (a process of one core compiles with
        # another XLA flag, so its programs are cached under other keys).
        wall([run("warmup", "--jobs", "1")])
        wall([run("warmup-pinned", "--jobs", "2", "--pin-workers")])
        stores = {
            "one at a time (--jobs 1)": ("one", 1),
            "two unpinned processes": ("unpinned", 2),
            "--jobs 2 --pin-workers": ("placed", 2),
        }
        commands = {
            "one at a time (--jobs 1)": [run("one", "--jobs", "1")],
            "two unpinned processes": [
                run("unpinned", "--jobs", "1", "--only", f"horizon={h}") for h in (5, 10)
            ],
            "--jobs 2 --pin-workers": [run("placed", "--jobs", "2", "--pin-workers")],
        }
        walls = {name: wall(cmds) for name, cmds in commands.items()}
        reference = learning_metrics(tmp / "one").reset_index(drop=True)
        same = {
            name: learning_metrics(tmp / store).reset_index(drop=True).equals(reference)
            for name, store in (
                ("two unpinned processes", "unpinned"),
                ("--jobs 2 --pin-workers", "placed"),
            )
        }
        trains = {name: training_seconds(tmp / store) for name, (store, _) in stores.items()}
        placed = pd.read_csv(tmp / "placed" / "runs.csv")[["horizon", "process_cores", "xla_flags"]]
    one = walls["one at a time (--jobs 1)"]
    one_train = sum(trains["one at a time (--jobs 1)"]) / 2
    print(
        "| configuration | wall (s) | wall throughput vs one at a time "
        "| train_s of each run (H = 5, 10) | training throughput vs one at a time |"
    )
    print("|---|---|---|---|---|")
    throughputs = {}
    for name, seconds in walls.items():
        at_once = stores[name][1]
        throughputs[name] = at_once * one_train / (sum(trains[name]) / len(trains[name]))
        each = ", ".join(f"{t:.1f}" for t in trains[name])
        print(
            f"| {name} | {seconds:.0f} | {one / seconds:.2f}x | {each} | {throughputs[name]:.2f}x |"
        )
    print(f"\n--jobs 2 --pin-workers' runs: {placed.to_dict('records')}")
    for name, equal in same.items():
        print(f"metrics of {name} equal to one at a time, bit for bit: {equal}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "walls_s": walls,
        "train_s": trains,
        "training_throughput": throughputs,
        "bit_for_bit": same,
        "placed_runs": placed.to_dict("records"),
    }
    args.out.write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()

"""How well `vebench time` predicts a real training run, measured under the same load.

The time table, claim 10 and the coverage table's hours take `vebench time`'s estimates
(`vebench/timing.py`: each part of a group timed in bursts, times the counts its spec fixes)
instead of full-run walls. This benchmark checks the estimate against the training it stands
for. For each configuration below (diminishing-horizon's cpu-scale groups on InvertedPendulum,
their seeds 0-2 as one program, the budget shortened to `--steps` so that the whole check takes
minutes), in turn, in one process:

1. the group's parts are timed as `vebench time` does (`timing.measure`: calibrate, `--rounds`
   rounds) and summed into the estimated training time of one program;
2. the same group trains (`Trainer.train`), and its phases (prefill, training intervals,
   evaluation: what the time table counts, compilation excluded) are summed;
3. the parts are timed again.

The estimate is the mean of 1 and 3, which bracket the training in time, so a change of the
host's load during the check falls on both sides alike; the host's 1-minute load average is
printed beside each. It prints one row per configuration (estimate, training, training /
estimate) and writes bench/results/timing_accuracy.json. Run: `python bench/timing_accuracy.py`
(about 10 minutes on 2 quiet CPU cores with a warm compilation cache).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
from pathlib import Path

from vebench import suite as suites
from vebench.timing import measure, train_seconds
from vebench.train import host_load, make_train

# diminishing-horizon's method rows at H = 5, and plain SAC (the ratio's denominator).
CONFIGS = {
    "SAC H=0": {"expansion": ("none",)},
    "SAC-CE oracle H=5": {"expansion": ("critic",), "model": ("oracle",), "horizon": ("5",)},
    "SAC-CE learned H=5": {"expansion": ("critic",), "model": ("learned",), "horizon": ("5",)},
    "SAC-AE oracle H=5": {"expansion": ("actor",), "model": ("oracle",), "horizon": ("5",)},
    "SAC-Retrace H=5": {"expansion": ("retrace",), "horizon": ("5",)},
}


def group_of(name: str, steps: int, evals: int) -> suites.SeedGroup:
    """The cpu-scale diminishing-horizon group `name` on InvertedPendulum, shortened."""
    scale = suites.load("diminishing-horizon").scale("cpu")
    filters = {"env": ("inverted_pendulum",), **CONFIGS[name]}
    (group,) = scale.only(filters).groups
    return dataclasses.replace(
        group, spec=dataclasses.replace(group.spec, steps=steps, evals=evals)
    )


PHASES = ("prefill", "train", "evaluate")  # the time table's phases (`data.training_seconds`)


def timed_estimate(group: suites.SeedGroup, rounds: int, burst_s: float) -> tuple[dict, float]:
    """(`vebench time`'s estimate of one program's seconds per phase, the median load): prefill;
    train, the intervals' iterations and model minibatches; evaluate, the evaluations."""
    (timer,) = measure([group], echo=lambda _: None, rounds=rounds, burst_s=burst_s)
    work, costs = timer.work, timer.costs()
    prefill, evaluate = costs.prefill_s, work.evals * costs.evaluate_s
    # These configurations analyse no targets (`analysis_s` is 0): the rest is the intervals'.
    train = train_seconds(work, costs) - prefill - evaluate
    phases = {"prefill": prefill, "train": train, "evaluate": evaluate}
    return phases, statistics.median(timer.loads)


def trained(group: suites.SeedGroup) -> tuple[dict, list[float], float]:
    """(the training's seconds per phase, of one program; each interval's seconds; the host's
    load after it)."""
    result = make_train(group.spec).train(list(group.seeds))
    intervals = [float(t) for t in result.metrics["time_train_s"][:, 0]]
    return {k: result.phase_s[k] for k in PHASES}, intervals, host_load()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="agent steps per run")
    parser.add_argument("--evals", type=int, default=2, help="evaluations (intervals) per run")
    parser.add_argument("--rounds", type=int, default=2, help="timing rounds per estimate")
    parser.add_argument("--burst", type=float, default=1.0, help="seconds per timed burst")
    parser.add_argument("--only", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--json", default="bench/results/timing_accuracy.json")
    args = parser.parse_args()

    rows = []
    print(
        "config | estimate (s): all (before, after) | training (s) | training / estimate | "
        "per phase, training / estimate: prefill, train, evaluate | intervals (s) | "
        "load before, during, after"
    )
    for name in args.only:
        group = group_of(name, args.steps, args.evals)
        before, load_before = timed_estimate(group, args.rounds, args.burst)
        phases, intervals, load_during = trained(group)
        after, load_after = timed_estimate(group, args.rounds, args.burst)
        estimate = {k: (before[k] + after[k]) / 2 for k in PHASES}
        total_est, total = sum(estimate.values()), sum(phases.values())
        by_phase = {k: phases[k] / estimate[k] if estimate[k] > 0 else float("nan") for k in PHASES}
        row = {
            "config": name,
            "steps": args.steps,
            "evals": args.evals,
            "seeds": list(group.seeds),
            "estimate_before_s": before,
            "estimate_after_s": after,
            "estimate_s": estimate,
            "training_s": phases,
            "interval_s": intervals,
            "training_over_estimate": total / total_est,
            "training_over_estimate_by_phase": by_phase,
            "host_load": [load_before, load_during, load_after],
        }
        rows.append(row)
        print(
            f"{name} | {total_est:.1f} ({sum(before.values()):.1f}, {sum(after.values()):.1f}) | "
            f"{total:.1f} | {total / total_est:.3f} | "
            + ", ".join(f"{by_phase[k]:.2f}" for k in PHASES)
            + " | "
            + ", ".join(f"{t:.1f}" for t in intervals)
            + f" | {load_before:.1f}, {load_during:.1f}, {load_after:.1f}",
            flush=True,
        )
    ratios = [r["training_over_estimate"] for r in rows]
    spread = f"{min(ratios):.3f} to {max(ratios):.3f}"
    print(f"training / estimate over {len(rows)} configurations: {spread}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

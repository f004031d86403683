"""Cost of recording a seed group in a growing store: appending its runs to the consolidated
tables (what writers do now) against rebuilding both tables (what every group cost before),
for stores of increasing size. Prints one row per size; the runs are synthetic, with the row
and metric counts of a cpu-scale InvertedPendulum run (50 intervals x 30 metrics)."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from vebench import results

INTERVALS, METRICS, GROUP = 50, 30, 3


def write_synthetic(out: Path, run_id: str, rng: np.random.Generator) -> None:
    steps = np.repeat(np.arange(1, INTERVALS + 1) * 1000, METRICS)
    names = np.tile([f"metric_{k}" for k in range(METRICS)], INTERVALS)
    metrics = pd.DataFrame(
        {"run_id": run_id, "env_step": steps, "metric": names, "value": rng.normal(size=len(steps))}
    )
    row = {"run_id": run_id, "seed": 0, "status": "complete", "final_return": 1.0, "env": "ip"}
    results.write_run(out, row, metrics)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,400,1600", help="runs in the store")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print("| runs in store | append one group (3 runs) | rebuild both tables | ratio |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        out, have = Path(tmp), 0
        for size in map(int, args.sizes.split(",")):
            for i in range(have, size):
                write_synthetic(out, f"r{i:06d}", rng)
            results.consolidate(out)
            have = size
            ids = [f"g{size}_{j}" for j in range(GROUP)]
            for rid in ids:
                write_synthetic(out, rid, rng)
            t0 = time.perf_counter()
            results.consolidate(out, ids)
            append_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            results.consolidate(out)
            rebuild_s = time.perf_counter() - t0
            have += GROUP
            print(
                f"| {size + GROUP} | {append_s * 1e3:.1f} ms | {rebuild_s * 1e3:.0f} ms | "
                f"{rebuild_s / append_s:.0f}x |"
            )


if __name__ == "__main__":
    main()

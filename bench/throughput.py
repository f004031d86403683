"""Throughput benchmark: gradient updates per second, seed scaling, and FLOP/s utilisation.

Prints a table and writes bench/results/throughput.json. Every figure is measured here, on the
machine it runs on, after compilation and one warm-up call (compile time is reported apart):

- updates/s of the jitted agent update alone (a `lax.scan` of N updates on a prefilled replay) at
  the paper's batch sizes, for SAC H=0, Retrace H=5, CE H=5 (oracle, learned) and AE H=5 oracle,
  on InvertedPendulum and Hopper;
- updates/s of a whole training interval (collection + updates + model fitting), the figure
  comparable to brax's trainer;
- the cost of 8 vmapped seeds against 1 (SAC H=0, InvertedPendulum);
- the H=0 update's FLOP/s (XLA's cost analysis of the compiled update times the measured rate)
  against a 4096x4096 float32 matrix product's FLOP/s;
- with --peer, brax's own SAC trainer's figures from bench/brax_peer.py, side by side;
- the H=5 / H=0 update-time ratios beside the paper's A100 ratios (its computation-time table);
- start-up (`--startup`): seconds from the command's start to the first update of a SAC H=0 run
  with a cold and a warm compilation cache, and the smoke suite's wall time cold and warm;
- with --store DIR (a cpu-scale diminishing-horizon store): the InvertedPendulum column's
  measured group times and, for the groups not yet run, an extrapolation, labelled as such.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from vebench.model_schedule import MODEL_SCHEDULES, run_minibatches
from vebench.report.data import ROW_LABEL
from vebench.report.timetable import PAPER_ENV, paper_times
from vebench.spec import RunSpec
from vebench.train import make_train

VEBENCH = str(Path(sys.executable).parent / "vebench")
PAPER_CONFIG = {"CE H=5 oracle": "SAC-CE", "AE H=5 oracle": "SAC-AE", "Retrace H=5": "Retrace"}

CONFIGS = [
    ("SAC H=0", dict()),
    ("Retrace H=5", dict(expansion="retrace", horizon=5)),
    ("CE H=5 oracle", dict(expansion="critic", model="oracle", horizon=5)),
    ("CE H=5 learned", dict(expansion="critic", model="learned", horizon=5)),
    ("AE H=5 oracle", dict(expansion="actor", model="oracle", horizon=5)),
]
# Updates per timed call, per env: enough for ~2-10 s per call on a 2-core CPU.
UPDATES = {
    "inverted_pendulum": {
        "SAC H=0": 400,
        "Retrace H=5": 200,
        "CE H=5 oracle": 100,
        "CE H=5 learned": 100,
        "AE H=5 oracle": 40,
    },
    "hopper": {
        "SAC H=0": 200,
        "Retrace H=5": 100,
        "CE H=5 oracle": 4,
        "CE H=5 learned": 50,
        "AE H=5 oracle": 2,
    },
}


def _timed(fn, *args, repeats=2):
    """Best wall time of `repeats` calls after one warm-up call."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def prefilled(trainer, seeds: int):
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(seeds, dtype=jnp.uint32))
    state = jax.jit(jax.vmap(trainer.programs.init))(keys)
    return jax.block_until_ready(jax.jit(jax.vmap(trainer.programs.prefill))(state))


def update_rate(env: str, label: str, kw: dict, seeds: int = 1) -> dict:
    """Updates/s of the update program alone, plus its compile time and FLOPs per update."""
    n = UPDATES[env][label]
    spec = RunSpec(env=env, evals=1, model_schedule="cpu", **kw)
    trainer = make_train(spec)
    state = prefilled(trainer, seeds)

    def many(s):
        return jax.lax.scan(lambda s, _: trainer.programs.update(s), s, None, length=n)[0]

    program = jax.jit(jax.vmap(many))
    t0 = time.perf_counter()
    compiled = program.lower(state).compile()
    compile_s = time.perf_counter() - t0
    seconds = _timed(compiled, state)
    single = jax.jit(jax.vmap(lambda s: trainer.programs.update(s)[0])).lower(state).compile()
    cost = single.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    flops = float(cost.get("flops", float("nan"))) / seeds
    return {
        "env": env,
        "config": label,
        "seeds": seeds,
        "batch_size": spec.resolve().batch_size,
        "updates_per_s": n * seeds / seconds,
        "program_s": seconds,
        "compile_s": compile_s,
        "flops_per_update": flops,
    }


def model_rate(env: str, minibatches: int = 20) -> dict:
    """Learned-model minibatches/s (one Adam step of the 5-member ensemble on 256 transitions
    per member) on a prefilled replay, and what each schedule's whole run costs at that rate."""
    spec = RunSpec(
        env=env, evals=1, expansion="critic", model="learned", horizon=5, model_schedule="cpu"
    ).resolve()
    trainer = make_train(spec)
    state = prefilled(trainer, 1)
    program = (
        jax.jit(jax.vmap(lambda s: trainer.programs.fit_model(s, minibatches)))
        .lower(state)
        .compile()
    )
    seconds = _timed(program, state)
    rate = minibatches / seconds
    per_run = {name: run_minibatches(s, spec) for name, s in MODEL_SCHEDULES.items()}
    return {
        "env": env,
        "minibatches_per_s": rate,
        "run_minibatches": per_run,
        "run_model_hours": {k: v / rate / 3600 for k, v in per_run.items()},
    }


def interval_rate(env: str, seeds: int = 1) -> dict:
    """Updates/s of whole training intervals (collect + update), SAC H=0, as brax measures."""
    spec = RunSpec(env=env, evals=10)
    trainer = make_train(spec)
    state = prefilled(trainer, seeds)
    iterations = jnp.int32(trainer.interval_iters[0])
    program = jax.jit(jax.vmap(trainer.programs.interval, in_axes=(0, None)))
    program = program.lower(state, iterations).compile()
    seconds = _timed(lambda s: program(s, iterations)[0], state)
    updates = trainer.interval_iters[0] * spec.resolve().num_envs
    return {
        "env": env,
        "config": "SAC H=0 training interval",
        "seeds": seeds,
        "updates_per_s": updates * seeds / seconds,
        "program_s": seconds,
    }


def matmul_flops(n: int = 4096) -> float:
    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    f = jax.jit(lambda a: a @ a)
    return 2 * n**3 / _timed(f, a, repeats=3)


def paper_ratio(env: str, label: str) -> float:
    """The paper's A100 time(H=5) / time(H=0) for `label`'s row (NaN where it has none)."""
    if env not in PAPER_ENV or label not in PAPER_CONFIG:
        return float("nan")
    t = paper_times()
    row = t[(t.env_group == PAPER_ENV[env]) & (t.method == PAPER_CONFIG[label])]
    at = dict(zip(row.horizon, row.minutes, strict=True))
    return at[5] / at[0]


def first_update_s(cache: Path, out: Path) -> float:
    """Seconds from the start of `vebench train` (SAC H=0, InvertedPendulum) to its first
    update, as the command prints it."""
    done = subprocess.run(
        [VEBENCH, "train", "--steps", "1024", "--evals", "1", "--out", str(out)]
        + ["--cache-dir", str(cache)],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(re.search(r"first update ([\d.]+)s after", done.stdout).group(1))


def timed_command(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(args, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0


def startup() -> dict:
    """First update cold and warm; the smoke suite cold and warm (each into a fresh store)."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cold = first_update_s(tmp / "cache", tmp / "a")
        warm = first_update_s(tmp / "cache", tmp / "b")
        smoke = [VEBENCH, "run", "smoke", "--scale", "smoke", "--cache-dir", str(tmp / "c2")]
        smoke_cold = timed_command(smoke + ["--out", str(tmp / "s1")])
        smoke_warm = timed_command(smoke + ["--out", str(tmp / "s2")])
    return {
        "first_update_cold_s": cold,
        "first_update_warm_s": warm,
        "smoke_cold_s": smoke_cold,
        "smoke_warm_s": smoke_warm,
    }


METHOD_LABEL = {("none", "none"): "SAC", **ROW_LABEL}  # the report's row names
HORIZONS = (1, 3, 5, 10, 20, 30)


def ip_column(store: Path, rates: dict) -> dict:
    """The InvertedPendulum column of diminishing-horizon at the cpu scale (3 seeds vmapped,
    31 groups): each group's measured training wall time (wall minus compile) where it is in
    `store`; elsewhere an extrapolation, linear in H through the method's measured groups (two
    or more), else from the H=0 group scaled by the bench's H=5 update-rate ratio, linearly in
    H. `rates`: config label -> updates/s on inverted_pendulum."""
    import numpy as np

    from vebench import results

    runs = results.load_runs(store)
    runs = runs[(runs.env == "inverted_pendulum") & runs.status.isin(["complete", "diverged"])]
    runs = runs.assign(train_s=runs.wall_s - runs.compile_s.fillna(0.0))
    groups = runs.drop_duplicates(["expansion", "model", "horizon", "started_at"])
    measured = {
        (METHOD_LABEL[(r.expansion, r.model)], int(r.horizon)): float(r.train_s)
        for r in groups.itertuples()
    }
    h0 = measured.get(("SAC", 0))
    bench_label = {
        "CE oracle": "CE H=5 oracle",
        "CE learned": "CE H=5 learned",
        "AE oracle": "AE H=5 oracle",
        "Retrace": "Retrace H=5",
    }
    cells = [{"method": "SAC", "horizon": 0, "seconds": h0, "measured": h0 is not None}]
    for method in ("CE oracle", "CE learned", "AE oracle", "AE learned", "Retrace"):
        points = {h: t for (m, h), t in measured.items() if m == method}
        for h in HORIZONS:
            if h in points:
                cells.append(
                    {"method": method, "horizon": h, "seconds": points[h], "measured": True}
                )
                continue
            if len(points) >= 2:
                slope, icpt = np.polyfit(list(points), list(points.values()), 1)
                t = icpt + slope * h
            elif h0 is not None:
                label = bench_label.get(method, "AE H=5 oracle")
                ratio = rates["SAC H=0"] / rates[label]
                if method == "AE learned":  # AE oracle's ratio times learned CE's over oracle CE's
                    ratio *= rates["CE H=5 oracle"] / rates["CE H=5 learned"]
                t = h0 * (1 + (ratio - 1) * h / 5)
            else:
                t = float("nan")
            cells.append({"method": method, "horizon": h, "seconds": float(t), "measured": False})
    done = sum(c["seconds"] for c in cells if c["measured"])
    rest = sum(c["seconds"] for c in cells if not c["measured"])
    return {"cells": cells, "measured_s": done, "extrapolated_s": rest, "total_s": done + rest}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="inverted_pendulum,hopper")
    parser.add_argument("--peer", type=Path, help="JSON written by bench/brax_peer.py")
    parser.add_argument("--out", type=Path, default=Path("bench/results/throughput.json"))
    parser.add_argument("--startup", action="store_true", help="time start-up (minutes)")
    parser.add_argument("--store", type=Path, help="a cpu-scale diminishing-horizon store")
    args = parser.parse_args()
    device = jax.devices()[0]
    print(f"device: {device.platform} {getattr(device, 'device_kind', '')}, jax {jax.__version__}")
    rows = []
    for env in args.envs.split(","):
        for label, kw in CONFIGS:
            rows.append(update_rate(env, label, kw))
            r = rows[-1]
            print(
                f"  {env:18s} {label:16s} {r['updates_per_s']:9.1f} updates/s "
                f"(compile {r['compile_s']:.0f}s)",
                flush=True,
            )
    models = [model_rate(env) for env in args.envs.split(",")]
    eight = update_rate("inverted_pendulum", "SAC H=0", {}, seeds=8)
    one = next(r for r in rows if r["env"] == "inverted_pendulum" and r["config"] == "SAC H=0")
    interval = interval_rate("inverted_pendulum")
    peak = matmul_flops()
    h0_flops = one["flops_per_update"] * one["updates_per_s"]

    print("\n| env | config | batch | updates/s | GFLOP/update |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['env']} | {r['config']} | {r['batch_size']} | {r['updates_per_s']:.1f} | "
            f"{r['flops_per_update'] / 1e9:.3f} |"
        )
    print("\n| env | model minibatches/s | schedule | minibatches per run | model hours per run |")
    print("|---|---|---|---|---|")
    for m in models:
        for name, n in m["run_minibatches"].items():
            print(
                f"| {m['env']} | {m['minibatches_per_s']:.1f} | {name} | {n:,} | "
                f"{m['run_model_hours'][name]:.2f} |"
            )
    print(
        "GFLOP/update is XLA's cost analysis of one compiled update. It counts a loop's body "
        "once, so the CE and AE rows (a scan over the H model steps) are lower bounds; "
        "Retrace's window of H + 1 transitions is batched, not looped, and counted in full."
    )
    print(
        f"\nSAC H=0 training interval (collect + update), inverted_pendulum: "
        f"{interval['updates_per_s']:.1f} updates/s"
    )
    print("\n| env | config | time(H=5) / time(H=0), this machine | paper (A100) |")
    print("|---|---|---|---|")
    for r in rows:
        if r["config"] == "SAC H=0":
            continue
        base = next(x for x in rows if x["env"] == r["env"] and x["config"] == "SAC H=0")
        r["ratio_h0"] = base["updates_per_s"] / r["updates_per_s"]
        r["paper_ratio_h0"] = paper_ratio(r["env"], r["config"])
        print(
            f"| {r['env']} | {r['config']} | {r['ratio_h0']:.2f}x | "
            f"{r['paper_ratio_h0']:.2f}x |".replace("| nanx |", "| - |")
        )
    ratio = (8 / eight["updates_per_s"]) / (1 / one["updates_per_s"])
    print(
        f"8 vmapped seeds: {eight['updates_per_s']:.1f} seed-updates/s; time of 8 seeds = "
        f"{ratio:.2f}x the time of 1 (target <= 4x)"
    )
    print(
        f"H=0 update: {h0_flops / 1e9:.1f} GFLOP/s; 4096^2 matmul: {peak / 1e9:.1f} GFLOP/s; "
        f"utilisation {h0_flops / peak:.0%} (target >= 50%)"
    )
    summary = {
        "device": str(device),
        "rows": rows,
        "models": models,
        "eight_seeds": eight,
        "interval": interval,
        "matmul_flops": peak,
        "h0_flops": h0_flops,
        "eight_vs_one_time_ratio": ratio,
    }
    if args.startup:
        summary["startup"] = start = startup()
        print(
            f"\nfirst update of SAC H=0 (inverted_pendulum): {start['first_update_cold_s']:.1f}s "
            f"cold cache, {start['first_update_warm_s']:.1f}s warm (target <= 15s); smoke suite "
            f"{start['smoke_cold_s']:.0f}s cold (target <= 180s), {start['smoke_warm_s']:.0f}s "
            "warm (target <= 60s)"
        )
    if args.store:
        rates = {r["config"]: r["updates_per_s"] for r in rows if r["env"] == "inverted_pendulum"}
        summary["ip_column"] = col = ip_column(args.store, rates)
        print(f"\nInvertedPendulum column of diminishing-horizon (cpu scale), from {args.store}:")
        print("| method | " + " | ".join(f"H={h}" for h in (0,) + HORIZONS) + " |")
        print("|---" * 8 + "|")
        for method in ("SAC", "CE oracle", "CE learned", "AE oracle", "AE learned", "Retrace"):
            cells = {c["horizon"]: c for c in col["cells"] if c["method"] == method}
            shown = [
                "-"
                if h not in cells
                else f"{cells[h]['seconds'] / 60:.0f}m" + ("" if cells[h]["measured"] else "*")
                for h in (0,) + HORIZONS
            ]
            print(f"| {method} | " + " | ".join(shown) + " |")
        print(
            f"measured {col['measured_s'] / 3600:.2f} h, extrapolated (*) "
            f"{col['extrapolated_s'] / 3600:.2f} h, total {col['total_s'] / 3600:.2f} h "
            "(target <= 12 h)"
        )
    if args.peer and args.peer.exists():
        peer = json.loads(args.peer.read_text())
        print("\nbrax 0.14 SAC trainer (separate venv, same settings), inverted_pendulum:")
        for p in peer:
            print(
                f"  seed {p['seed']}: {p.get('train_only_updates_per_s', p['updates_per_s']):.1f}"
                f" updates/s (training only), final return {p['final_return']:.1f}, "
                f"compile {p['compile_s']:.0f}s"
            )
        brax_rate = sorted(p.get("train_only_updates_per_s", p["updates_per_s"]) for p in peer)
        brax_median = brax_rate[len(brax_rate) // 2]
        print(
            f"vebench SAC H=0 / brax: update {one['updates_per_s'] / brax_median:.2f}x, "
            f"training interval {interval['updates_per_s'] / brax_median:.2f}x (target >= 2x)"
        )
        summary["peer"] = peer
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2, default=str))
    print(f"\nwritten: {args.out}")


if __name__ == "__main__":
    main()

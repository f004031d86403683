"""The driver of one run: `make_train(spec) -> Trainer`; `Trainer.train(seeds)` compiles the
run's programs (`vebench.programs`), vmapped over the seeds, and runs them, timing each part.

A run is `init`, `prefill`, then `evals` log intervals, each one `interval` program (one jitted
loop over collection steps) followed by `evaluate` (and, for target-variance runs, the target
analysis). `Trainer.train([0, 1, 2, 3])` runs four seeds as one program.

Start-up: the programs are lowered from abstract shapes (`jax.eval_shape`, no data). Only the
programs needed before the first update (init, prefill, interval) are compiled before it; the
evaluation and the target analysis are compiled after the first interval, outside its timing.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from vebench import diagnostics, hostspeed
from vebench.checkpoint import TrainCheckpoint
from vebench.programs import RunPrograms, TrainState
from vebench.spec import RunSpec

PHASES = ("collect", "model_fit", "update")
PHASE_METRIC = {"collect": "collect", "model_fit": "model", "update": "update"}
# Programs whose iteration count is an argument shared by the seeds (not vmapped).
COUNTED = ("interval", "model_minibatches")


@dataclasses.dataclass
class TrainResult:
    """Metrics per log interval: each array is [intervals, seeds]; times are seconds.

    compile_s: compilation (ahead of time) of every program; first_update_s: seconds from the
    start of `train` to the dispatch of the first training interval (the first agent update)."""

    seeds: list[int]
    metrics: dict[str, np.ndarray]
    compile_s: float
    phase_s: dict[str, float]
    final_state: Any = None  # the TrainState after the last interval (leading seed axis)
    first_update_s: float = float("nan")
    resumed_from: int = 0  # intervals restored from a checkpoint (0: trained from the start)


class Trainer:
    """Compiles and runs the programs of one resolved `RunSpec` (`vebench.programs`)."""

    def __init__(self, spec: RunSpec):
        self.programs = RunPrograms(spec)
        self.spec = self.programs.spec
        self.env = self.programs.env
        self.prefill_iters = self.programs.prefill_iters
        self.replay_rows = self.programs.replay_rows
        self.interval_iters = self.programs.interval_iters
        self._programs: dict[str, Callable] = {}
        self._executables: dict[tuple[str, int], Callable] = {}

    def _single_seed(self, name: str) -> Callable:
        p, E = self.programs, self.spec.num_envs
        return {
            "init": p.init,
            "prefill": p.prefill,
            "interval": p.interval,
            "evaluate": p.evaluate,
            "target_variance": lambda s: diagnostics.target_variance(p, s),
            # One collection iteration's phases on their own, for the phase split.
            "collect": lambda s: p.collect(s, False),
            "model_fit": lambda s: p.fit_model(s, p.step_minibatches(s)),
            "update": lambda s: jax.lax.scan(lambda s, _: p.update(s), s, None, length=E)[0],
            # Counted part of a run for `vebench.timing` (beside `interval`): k minibatches.
            "model_minibatches": lambda s, k: p.fit_model(s, k),
        }[name]

    def _program(self, name: str) -> Callable:
        """The jitted program `name`, vmapped over a leading seed axis."""
        if name not in self._programs:
            in_axes = (0, None) if name in COUNTED else 0
            self._programs[name] = jax.jit(jax.vmap(self._single_seed(name), in_axes=in_axes))
        return self._programs[name]

    def _compiled(self, name: str, keys: jax.ShapeDtypeStruct, state, times: dict) -> Callable:
        """The executable of `name` for `keys.shape[0]` seeds, lowered from abstract shapes
        (`keys`: the seeds' PRNG keys; `state`: the TrainState's shapes) and kept: a second
        `train` call with as many seeds reuses it. Adds its compile time to `times`."""
        seeds = keys.shape[0]
        if (name, seeds) not in self._executables:
            t0 = time.perf_counter()
            if name == "init":
                args = (keys,)
            elif name in COUNTED:
                args = (state, jax.ShapeDtypeStruct((), jnp.int32))
            else:
                args = (state,)
            self._executables[(name, seeds)] = self._program(name).lower(*args).compile()
            times["compile"] += time.perf_counter() - t0
        return self._executables[(name, seeds)]

    def _abstract_inputs(self, seeds: int) -> tuple[jax.ShapeDtypeStruct, Any]:
        """The shapes the programs of `seeds` vmapped seeds are lowered from: the seeds' PRNG
        keys and the TrainState that `init` makes of them (no data)."""
        keys = jax.eval_shape(jax.vmap(jax.random.PRNGKey), jnp.zeros((seeds,), jnp.uint32))
        return keys, jax.eval_shape(self._program("init"), keys)

    def executables(self, names, seeds: int) -> tuple[dict[str, Callable], float]:
        """The compiled programs `names` for `seeds` vmapped seeds (kept, as `train` keeps
        them), and the seconds their compilation took."""
        keys, state = self._abstract_inputs(seeds)
        times = {"compile": 0.0}
        return {n: self._compiled(n, keys, state, times) for n in names}, times["compile"]

    def _profile_phases(self, state: TrainState, compiled) -> dict[str, float]:
        """Each phase's share of one collection iteration, from timing its program alone."""
        costs = {}
        for phase in PHASES:
            exe = compiled(phase)
            jax.block_until_ready(exe(state))
            t0 = time.perf_counter()
            jax.block_until_ready(exe(state))
            costs[phase] = time.perf_counter() - t0
        return {p: c / sum(costs.values()) for p, c in costs.items()}

    def train(
        self,
        seeds: list[int],
        on_interval: Callable[[int, dict], None] | None = None,
        checkpoint: TrainCheckpoint | None = None,
    ) -> TrainResult:
        """Run every seed of `seeds` as one vmapped program; returns per-interval metrics.

        With `checkpoint`, training starts from its newest saved state when there is one (the
        intervals before it are not run again, their metric rows come from the checkpoint) and
        the state is offered to it after every interval (`TrainCheckpoint.offer`). Before each
        interval after the first (restored or trained), the checkpoint may stop the training
        (`TrainCheckpoint.stop_if_late`, raising `StoppedForTime`) where the interval, as long
        as the one before it (`expected_interval_s`), would end after its stop time.

        Compile time is measured apart (ahead-of-time lowering and compiling of each program);
        `phase_s` holds the wall time spent in prefill, training intervals and evaluation.
        Collection, model fitting and updates interleave inside one interval program, so their
        split (`time_collect_s`, `time_model_s`, `time_update_s` per interval) is estimated: each
        phase's program is timed on its own once (with `spec.profile_phases`), and the measured
        interval time is divided in those proportions.
        """
        t_start = time.perf_counter()
        n = len(seeds)
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds, jnp.uint32))
        times = {"compile": 0.0}
        abstract_keys, abstract_state = self._abstract_inputs(n)

        def compiled(name):
            return self._compiled(name, abstract_keys, abstract_state, times)

        init, prefill, interval = compiled("init"), compiled("prefill"), compiled("interval")
        phase_s = {"prefill": 0.0, "train": 0.0, "evaluate": 0.0}
        rows: list[dict[str, np.ndarray]] = []
        first_update_s = float("nan")
        restored = checkpoint.restore(abstract_state) if checkpoint is not None else None
        if restored is None:
            start = 0
            t0 = time.perf_counter()
            state = jax.block_until_ready(prefill(init(keys)))
            phase_s["prefill"] += time.perf_counter() - t0
        else:
            start, state, rows, record = restored
            phase_s.update(record["phase_s"])
            first_update_s = record["first_update_s"]
        shares = self._profile_phases(state, compiled) if self.spec.profile_phases else {}
        for i in range(start, self.spec.evals):
            if checkpoint is not None and rows:  # a stop time: does interval i fit before it?
                iters = self.interval_iters[i - 1], self.interval_iters[i]
                checkpoint.stop_if_late(i, expected_interval_s(rows[-1], *iters))
            t0 = time.perf_counter()
            if i == 0:
                first_update_s = t0 - t_start
            state, metrics = jax.block_until_ready(
                interval(state, jnp.int32(self.interval_iters[i]))
            )
            t1 = time.perf_counter()
            evaluate = compiled("evaluate")  # compiled after the first interval, not before it
            t_eval = time.perf_counter()
            eval_return = jax.block_until_ready(evaluate(state))
            t2 = time.perf_counter()
            phase_s["train"] += t1 - t0
            phase_s["evaluate"] += t2 - t_eval
            row = {k: np.asarray(v) for k, v in metrics.items()}
            row["eval_return"] = np.asarray(eval_return)
            row["time_train_s"] = np.full(n, t1 - t0)
            row["time_eval_s"] = np.full(n, t2 - t_eval)
            row["host_load"] = np.full(n, host_load())
            row["host_gflops"] = np.full(n, hostspeed.matmul_gflops())
            if self.programs.tv_oracle is not None:
                analyse = compiled("target_variance")
                t2 = time.perf_counter()
                tv = jax.block_until_ready(analyse(state))
                row.update({k: np.asarray(v) for k, v in tv.items()})
                row["time_tv_s"] = np.full(n, time.perf_counter() - t2)
                phase_s["target_variance"] = phase_s.get("target_variance", 0.0) + float(
                    row["time_tv_s"][0]
                )
            for phase, share in shares.items():
                row[f"time_{PHASE_METRIC[phase]}_s"] = np.full(n, share * (t1 - t0))
                phase_s[phase] = phase_s.get(phase, 0.0) + share * (t1 - t0)
            rows.append(row)
            if on_interval is not None:
                on_interval(i, row)
            if checkpoint is not None:
                record = {"phase_s": dict(phase_s), "first_update_s": first_update_s}
                checkpoint.offer(i + 1, state, list(rows), record, i + 1 == self.spec.evals)
        stacked = {k: np.stack([r[k] for r in rows]) for k in rows[0]}
        return TrainResult(
            list(seeds), stacked, times["compile"], phase_s, state, first_update_s, start
        )


def expected_interval_s(last: dict[str, np.ndarray], last_iters: int, next_iters: int) -> float:
    """Seconds the next interval of `next_iters` collection iterations is expected to take,
    from the metric row `last` of the one before it (`last_iters` iterations; each metric an
    array over seeds): its training time scaled to the next interval's iterations, plus its
    evaluation and target-variance analysis, which do not depend on them."""
    per_iter = float(last["time_train_s"][0]) / max(last_iters, 1)
    fixed = float(last["time_eval_s"][0]) + float(last.get("time_tv_s", [0.0])[0])
    return per_iter * next_iters + fixed


# Metrics that measure the host, not the run (wall times, load): two trainings of one spec and
# seeds agree bit for bit on every other metric, and differ on these.
HOST_MEASUREMENTS = ("time_", "host_")


def is_host_measurement(metric: str) -> bool:
    """Whether `metric` is a measurement of the host (`HOST_MEASUREMENTS`)."""
    return metric.startswith(HOST_MEASUREMENTS)


def host_load() -> float:
    """The host's 1-minute load average (processes running or waiting for a core; NaN where the
    OS keeps none). Beside the host's cores (`host_cores` of the run row) it says how contended
    the CPU was while an interval trained, which a timing compared across runs needs."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return float("nan")


def make_train(spec: RunSpec) -> Trainer:
    """The trainer of `spec` (resolved and validated); call `.train(seeds)`."""
    return Trainer(spec)

"""Peer baseline: brax 0.14's own SAC trainer on InvertedPendulum.

Runs ``brax.training.agents.sac.train`` on
``brax.envs.get_environment('inverted_pendulum', backend='generalized')`` at
the settings of the paper's InvertedPendulum experiment and measures, per
seed, what the trainer itself costs on this machine's CPU.

Why a separate venv: brax 0.14.2's SAC trainer is built on ``jax.pmap``,
which jax 0.10 broke, so it needs jax/jaxlib <= 0.9.2. The main project uses
a newer jax; this script therefore runs with ``.venv-brax-peer/bin/python``,
built from ``bench/requirements-brax-peer.txt``. It does not import vebench.

Setting mapping (paper -> sac.train keyword):
  10k steps -> num_timesteps (brax counts *physics* env steps, i.e.
  action_repeat per agent step), episode_length=1000 (also physics steps, so
  250 agent steps and a maximum return of 1000), action_repeat=4, num_envs=1,
  min_replay_size=512 (prefill: 512 agent steps = 2048 env steps),
  batch_size=256, discounting=0.95, learning_rate=3e-4 (policy and Q; brax
  hardcodes the alpha learning rate to 3e-4, which matches), tau=0.005,
  grad_updates_per_step=1, reward_scaling=1, normalize_observations=True,
  num_evals=11 (one eval before training + 10 after each training epoch),
  max_replay_size=num_timesteps, num_eval_envs=128, network 2x256
  (make_sac_networks' default hidden_layer_sizes=(256, 256), passed
  explicitly). No equivalent: target entropy (fixed at -0.5*action_size),
  alpha learning rate (fixed), eval is stochastic (deterministic_eval=False,
  brax's default).

Measurements (all wall clock, time.perf_counter, recorded in progress_fn):
  wall_s     t(train() returns) - t(train() called).
  compile_s  t(first progress callback with step > 0) - t(train() called).
             brax calls progress_fn once at step 0 (after compiling and
             running the initial eval), then after each training epoch.
             The step>0 callback is the first one after the training epoch
             has been compiled, so compile_s = eval compile + initial eval +
             prefill compile/run + training-epoch compile + first epoch + one
             eval. (first_cb_s is the step-0 callback time, for reference.)
  updates    gradient updates performed by the whole run:
             (final env_steps - prefill env steps) / (action_repeat*num_envs)
             * grad_updates_per_step, the same arithmetic brax uses.
  updates_per_s
             updates performed AFTER the first step>0 callback, divided by
             t(last callback) - t(first step>0 callback). This interval holds
             epochs 2..N and their evals, so it excludes all compilation but
             includes evaluation time (128 envs x 250 steps per eval).
  train_only_updates_per_s
             same updates divided by the difference in brax's own
             'training/walltime' metric between those callbacks: the pure
             training-epoch time, with evaluation excluded.
  final_return  metrics['eval/episode_reward'] at the last callback.
"""

import argparse
import functools
import json
import time

import brax
import jax
from brax import envs
from brax.training.agents.sac import networks as sac_networks
from brax.training.agents.sac import train as sac

ACTION_REPEAT = 4
NUM_ENVS = 1
MIN_REPLAY = 512
GRAD_UPDATES_PER_STEP = 1


def run_seed(seed: int, steps: int, num_evals: int) -> dict:
    env = envs.get_environment("inverted_pendulum", backend="generalized")
    log = []  # (perf_counter, step, metrics)

    def progress(step, metrics):
        log.append((time.perf_counter(), int(step), dict(metrics)))

    t0 = time.perf_counter()
    sac.train(
        environment=env,
        num_timesteps=steps,
        episode_length=1000,
        action_repeat=ACTION_REPEAT,
        num_envs=NUM_ENVS,
        num_eval_envs=128,
        learning_rate=3e-4,
        discounting=0.95,
        seed=seed,
        batch_size=256,
        num_evals=num_evals,
        normalize_observations=True,
        reward_scaling=1.0,
        tau=0.005,
        min_replay_size=MIN_REPLAY,
        max_replay_size=max(steps, 10000),
        grad_updates_per_step=GRAD_UPDATES_PER_STEP,
        network_factory=functools.partial(
            sac_networks.make_sac_networks, hidden_layer_sizes=(256, 256)
        ),
        progress_fn=progress,
    )
    t_end = time.perf_counter()

    per_agent_step = ACTION_REPEAT * NUM_ENVS
    prefill_env_steps = -(-MIN_REPLAY // NUM_ENVS) * per_agent_step

    def updates_at(step):
        return (step - prefill_env_steps) // per_agent_step * GRAD_UPDATES_PER_STEP

    train_cbs = [c for c in log if c[1] > 0]
    first, last = train_cbs[0], train_cbs[-1]
    upd_after = updates_at(last[1]) - updates_at(first[1])
    dt = last[0] - first[0]
    dt_train = last[2]["training/walltime"] - first[2]["training/walltime"]
    return {
        "seed": seed,
        "final_return": float(last[2]["eval/episode_reward"]),
        "updates": int(updates_at(last[1])),
        "env_steps": last[1],
        "wall_s": t_end - t0,
        "first_cb_s": log[0][0] - t0,
        "compile_s": first[0] - t0,
        "updates_per_s": upd_after / dt if dt > 0 else float("nan"),
        "train_only_updates_per_s": upd_after / dt_train if dt_train > 0 else float("nan"),
        "jax_version": jax.__version__,
        "brax_version": brax.__version__,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--num-evals", type=int, default=11)
    ap.add_argument("--json", default=None, help="write results list here")
    args = ap.parse_args()

    results = []
    for seed in (int(s) for s in args.seeds.split(",") if s.strip()):
        r = run_seed(seed, args.steps, args.num_evals)
        results.append(r)
        print(
            f"brax-peer seed={r['seed']} final_return={r['final_return']:.1f}"
            f" updates={r['updates']} wall={r['wall_s']:.1f}s"
            f" compile={r['compile_s']:.1f}s"
            f" updates/s={r['updates_per_s']:.1f}"
            f" (train-only {r['train_only_updates_per_s']:.1f})"
            f" jax={r['jax_version']} brax={r['brax_version']}",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()

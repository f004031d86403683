"""Why actor expansion fails at long horizons on InvertedPendulum: a measurement at the start of
training, printed as a table.

InvertedPendulum's reward is 1 per step while the pole is up, whatever the action, and an episode
ends when it falls. The AE objective -Q^H(s, a) / (H + 1) then depends on the policy only
through the terminal value gamma^H Q(s_H, a_H) of rollouts still alive at step H (and the entropy
terms): the rewards have no pathwise gradient, and termination is a step. For each H this builds
the SAC-AE oracle run (seed 0), fills its replay with the uniform-random prefill, and measures
`vebench.diagnostics.actor_expansion_signal` on 1,024 replay states with the initial policy: the
share of H-step rollouts alive at step H, and the norm of the policy gradient without entropy.

Usage: `.venv/bin/python bench/ae_termination.py [--horizons 1,3,5,10,20,30]` (about 15 s of
compilation per H on 2 CPU cores).
"""

from __future__ import annotations

import argparse

import jax

from vebench.diagnostics import actor_expansion_signal
from vebench.spec import RunSpec
from vebench.train import make_train


def at_start(horizon: int, seed: int = 0) -> tuple[float, float]:
    spec = RunSpec(env="inverted_pendulum", expansion="actor", model="oracle", horizon=horizon)
    p = make_train(spec).programs
    state = jax.jit(p.prefill)(jax.jit(p.init)(jax.random.PRNGKey(seed)))
    alive, grad = jax.jit(lambda s: actor_expansion_signal(p, s))(state)
    return float(alive), float(grad)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", default="1,3,5,10,20,30")
    args = ap.parse_args()
    print("| H | rollouts alive at H | policy-gradient norm without entropy |")
    print("|---|---|---|")
    for h in (int(h) for h in args.horizons.split(",")):
        alive, grad = at_start(h)
        print(f"| {h} | {alive:.3f} | {grad:.3g} |")
    print(f"(jax {jax.__version__} on {jax.devices()[0].platform}; 1,024 replay states, seed 0)")


if __name__ == "__main__":
    main()

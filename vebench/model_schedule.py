"""How much the learned model trains: named schedules, recorded in every run row.

A schedule counts ensemble minibatches the way the authors' code does
(``model_based_rl/dynamics_models/network_model.py``, ``train``): a fit of E epochs over a replay
holding N transitions is ``floor(N / batch_size * E)`` minibatches of ``batch_size`` transitions
drawn uniformly (with replacement) from the replay. The model is fitted once before training on
the prefilled replay (``pretrain_epochs``) and once after every collection step
(``epochs_per_step``).

- ``paper``: the authors' schedule: 200 pre-training epochs, one epoch after every collection
  step, Adam at 3e-4 (about 195,000 minibatches in an InvertedPendulum run, 15 million on Hopper).
- ``cpu``: a named cheaper schedule for the smoke and cpu scales: 10 pre-training epochs and
  1/20 of an epoch after every collection step (at least one minibatch), Adam at 1e-3 (about
  10,000 minibatches on InvertedPendulum). Runs on it are a setting of their own in reports,
  never pooled with ``paper``.
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class ModelSchedule:
    name: str
    pretrain_epochs: float
    epochs_per_step: float
    learning_rate: float
    min_minibatches_per_step: int = 0

    def minibatches(
        self, replay_transitions: int, epochs: float, batch_size: int, minimum: int = 0
    ) -> int:
        """floor(N / batch_size * epochs), at least `minimum`."""
        return max(minimum, math.floor(replay_transitions / batch_size * epochs))

    def pretrain_minibatches(self, replay_transitions: int, batch_size: int) -> int:
        return self.minibatches(replay_transitions, self.pretrain_epochs, batch_size)

    def step_minibatches(self, replay_transitions: int, batch_size: int) -> int:
        return self.minibatches(
            replay_transitions, self.epochs_per_step, batch_size, self.min_minibatches_per_step
        )


MODEL_SCHEDULES = {
    "paper": ModelSchedule("paper", pretrain_epochs=200.0, epochs_per_step=1.0, learning_rate=3e-4),
    "cpu": ModelSchedule(
        "cpu",
        pretrain_epochs=10.0,
        epochs_per_step=0.05,
        learning_rate=1e-3,
        min_minibatches_per_step=1,
    ),
}
SCHEDULE_NAMES = tuple(MODEL_SCHEDULES)


def run_minibatches(
    schedule: ModelSchedule,
    *,
    steps: int,
    num_envs: int,
    min_replay: int,
    replay_size: int,
    batch_size: int,
) -> int:
    """Model minibatches of a whole run under `schedule`, with the trainer's budget arithmetic
    (`vebench.train.Trainer`): prefill ceil(min_replay / E) rows, then one row of E transitions
    per collection step, the replay capped at replay_size // E rows."""
    prefill = math.ceil(min_replay / num_envs)
    iters = max(math.ceil((steps - prefill * num_envs) / num_envs), 1)
    cap = max(min(replay_size, steps) // num_envs, prefill + 1)
    total = schedule.pretrain_minibatches(prefill * num_envs, batch_size)
    for i in range(1, iters + 1):
        total += schedule.step_minibatches(min(prefill + i, cap) * num_envs, batch_size)
    return total

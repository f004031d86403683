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
import fractions


@dataclasses.dataclass(frozen=True)
class ModelSchedule:
    name: str
    pretrain_epochs: float
    epochs_per_step: float
    learning_rate: float
    min_minibatches_per_step: int = 0

    @staticmethod
    def minibatches(replay_transitions, epochs: float, batch_size: int):
        """floor(N / batch_size * epochs) with the epochs as an exact fraction, so that a Python
        int and a traced int32 N (the trainer's) give the same count."""
        e = fractions.Fraction(epochs).limit_denominator(1000)
        return (replay_transitions * e.numerator) // (batch_size * e.denominator)

    def pretrain_minibatches(self, replay_transitions: int, batch_size: int) -> int:
        return self.minibatches(replay_transitions, self.pretrain_epochs, batch_size)

    def step_minibatches(self, replay_transitions, batch_size: int, maximum=max):
        """After a collection step, at least `min_minibatches_per_step`; `maximum`: `max` for
        Python ints, `jnp.maximum` for traced ones."""
        count = self.minibatches(replay_transitions, self.epochs_per_step, batch_size)
        return maximum(count, self.min_minibatches_per_step)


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


def run_minibatches(schedule: ModelSchedule, spec) -> int:
    """Model minibatches of a whole run of the resolved `spec` under `schedule`, on the
    trainer's collection schedule (`RunSpec.budget`): pre-training on the prefilled replay,
    then one fit after each collection step, the replay capped at its capacity."""
    budget, E = spec.budget(), spec.num_envs
    rows = budget.prefill_iters
    total = schedule.pretrain_minibatches(rows * E, spec.model_batch_size)
    for _ in range(sum(budget.interval_iters)):
        rows = min(rows + 1, budget.replay_rows)
        total += schedule.step_minibatches(rows * E, spec.model_batch_size)
    return total

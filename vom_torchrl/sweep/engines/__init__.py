"""How a sweep's trials are run, chosen by the pipeline's ``executor`` key: ``ray`` is a Ray Tune
experiment (search, early stopping, retries), ``slurm`` a job array for a grid or journal-sharing
Optuna workers for a study, and any other executor (``local``, a user's) runs trials in batches
of ``parallel_trials`` on it.

An engine is one class registered in :data:`SWEEP_ENGINES` under the executor's name."""

from __future__ import annotations

from vom_torchrl.sweep.engines import batched, slurm, tune  # noqa: F401  (each registers itself)
from vom_torchrl.sweep.engines.base import SWEEP_ENGINES, SweepEngine, sweep_engine

__all__ = ["SWEEP_ENGINES", "SweepEngine", "sweep_engine"]

"""Where the pipeline's jobs run, chosen by one key, ``executor``: ``local`` (worker processes on
this machine, the default), ``ray`` (a Ray cluster) or ``slurm`` (SLURM through submitit).

Each executor is one class registered in :data:`EXECUTORS`; a user's module (named under
``imports``) adds another with ``@EXECUTORS.register("name")`` on a subclass of :class:`Executor`.
"""

from __future__ import annotations

from vom_torchrl.pipeline.executors import local, ray, slurm  # noqa: F401  (each registers itself)
from vom_torchrl.pipeline.executors.base import (
    EXECUTORS,
    Executor,
    ExecutorSettings,
    SlurmSettings,
    executor_settings,
    make_executor,
)

__all__ = ["EXECUTORS", "Executor", "ExecutorSettings", "SlurmSettings", "executor_settings", "make_executor"]

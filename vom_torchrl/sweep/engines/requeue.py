"""What makes a submitit job requeue itself: a callable with a ``checkpoint`` method, which
submitit calls on a timeout or preemption signal and whose result it submits again."""

from __future__ import annotations

from typing import Any

from vom_torchrl.extras import require


class Requeueable:
    """A submitit callable requeued by submitting the same call again: what it runs resumes from
    its own checkpoints (a trial's pipeline folder, a worker's note), so nothing else is saved."""

    def checkpoint(self, *args: Any, **kwargs: Any) -> Any:
        submitit = require("submitit", "slurm", "executor 'slurm'")
        return submitit.helpers.DelayedSubmission(self, *args, **kwargs)

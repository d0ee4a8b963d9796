"""Every step of a graph in this process, one after another: for a process that is itself one job
of an engine (a SLURM array task, an Optuna journal worker, a Ray Tune trial) and trains at one CPU.

A pool of one worker there would only run the same steps in the same order, after paying the
library's import once more in its fork server (seconds per job, most of a tiny trial); a step's
failure is still its own (:func:`~vom_torchrl.pipeline.steps.run_step` returns it), and a process
that dies takes its job with it, which the engine retries or records."""

from __future__ import annotations

from collections.abc import Sequence

from vom_torchrl.pipeline.executors.base import Executor
from vom_torchrl.pipeline.steps import GraphResult, Step, check_graph, run_step


class InProcessExecutor(Executor):
    """The steps in graph order (each after its needs, which :func:`check_graph` guarantees come
    first); a step whose needs failed fails without running, as on every engine."""

    def run(self, steps: Sequence[Step], imports: list[str]) -> GraphResult:
        steps = list(steps)
        check_graph(steps)
        result = GraphResult()
        for step in steps:
            result.outcomes[step.key] = run_step(step, imports, {n: result.outcomes[n] for n in step.needs})
        return result

"""``executor: ray``: every step a Ray task declaring its CPUs, the graph's edges as Ray object
dependencies (a step's task receives the outcomes of the steps it needs, so Ray starts it only
when they are done), scheduled by the cluster. Needs the ``ray`` extra."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import warnings
from collections.abc import Iterator
from typing import Any

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import require
from vom_torchrl.pipeline.executors.base import EXECUTORS, Executor, ExecutorSettings, Progress
from vom_torchrl.pipeline.steps import GraphResult, Step, StepOutcome, check_graph, run_step


def run_after(step: Step, imports: list[str], *needed: StepOutcome) -> StepOutcome:
    """:func:`run_step` with the needed steps' outcomes as positional arguments: Ray resolves
    object references only at the top level of a task's arguments."""
    return run_step(step, imports, {o.key: o for o in needed})


@EXECUTORS.register("ray")
class RayExecutor(Executor):
    """``ray_address``: None starts a Ray instance on this machine (or joins the one ``RAY_ADDRESS``
    names), ``auto`` joins the cluster this node belongs to, ``ray://host:port`` a remote one. A
    Ray already initialised in this process (a notebook, a test) is used as it is."""

    def check(self) -> None:
        require("ray", "ray", "executor 'ray'")

    def run(self, steps, imports: list[str]) -> GraphResult:
        ray = require("ray", "ray", "executor 'ray'")
        steps = list(steps)
        check_graph(steps)
        started_here = connect(ray, self.settings)
        task = ray.remote(run_after)
        refs: dict[str, Any] = {}
        for step in steps:  # a step's needs come before it (check_graph)
            refs[step.key] = task.options(num_cpus=step.cpus, name=step.key, max_retries=0).remote(
                step, imports, *(refs[n] for n in step.needs))
        by_ref = {ref: step for step, ref in zip(steps, refs.values())}
        result = GraphResult()
        bar = Progress(steps, self.settings.progress)
        try:
            waiting = list(by_ref)
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1, timeout=2.0)
                for ref in done:
                    step = by_ref[ref]
                    try:
                        result.outcomes[step.key] = ray.get(ref)
                    except ray.exceptions.RayError as err:  # the worker died, or a needed task did
                        result.outcomes[step.key] = StepOutcome(step.key, False, error=f"ray: {first_line(err)}",
                                                                log=step.log)
                    bar.finished(result.outcomes[step.key])
                bar.show([by_ref[r] for r in waiting])
        except BaseException:
            for ref in by_ref:
                ray.cancel(ref, force=True)
            raise
        finally:
            bar.close()
            if started_here:
                ray.shutdown()
        return result


@contextlib.contextmanager
def quiet_logger(name: str) -> Iterator[None]:
    """The logger ``name`` at WARNING for the block: Ray's INFO notices would run over the
    driver's own lines."""
    logger = logging.getLogger(name)
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def connect(ray: Any, settings: ExecutorSettings) -> bool:
    """Ray initialised for ``settings.ray_address``; True where this call started it (and so
    should shut it down), False where this process had it already (a notebook, a test)."""
    if ray.is_initialized():
        return False
    address = settings.ray_address
    local = address is None and "RAY_ADDRESS" not in os.environ
    # a Ray started here runs its workers from this interpreter's import path (user modules)
    runtime_env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}} if local else None
    # Ray runs its workers at nice 15, to keep its own daemons responsive; the jobs started here
    # run at the priority the local executor's workers have, or anything else on the machine
    # would starve them
    system = {"worker_niceness": 0} if local else None
    try:
        # Ray Client logs and warns before it raises; the one line below says it
        with warnings.catch_warnings(), quiet_logger("ray.client_builder"):
            warnings.simplefilter("ignore")
            ray.init(address=address, runtime_env=runtime_env, include_dashboard=False, log_to_driver=False,
                     num_cpus=settings.jobs if local else None, _system_config=system)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise VomError(f"cannot reach the Ray cluster at {address or 'RAY_ADDRESS'}: {first_line(err)}") from None
    return True

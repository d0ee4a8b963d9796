"""``executor: slurm``: every step a SLURM job submitted through submitit, once the steps it needs
are done, at most ``jobs`` queued at once. Needs the ``slurm`` extra. ``slurm.cluster: local``
runs the same jobs through submitit's local executor (a laptop, the tests)."""

from __future__ import annotations

import shutil
import time
from typing import Any

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import require
from vom_torchrl.pipeline.executors.base import EXECUTORS, ExecutorSettings, PollingExecutor
from vom_torchrl.pipeline.steps import Step, StepOutcome, run_step


@EXECUTORS.register("slurm")
class SlurmExecutor(PollingExecutor):
    """One submitit job per step, with the ``slurm`` keys as its parameters; submitit's files go
    to ``slurm.folder`` (default ``OUT/submitit``), the step's own log to the run folder."""

    def check(self) -> None:
        """The extra, and a SLURM to submit to: without ``sbatch`` on the path submitit would run
        every job on this machine in silence (its ``AutoExecutor`` falls back to local), so that is
        refused unless ``slurm.cluster: local`` asks for it."""
        require("submitit", "slurm", "executor 'slurm'")
        missing = [tool for tool in ("sbatch", "srun") if shutil.which(tool) is None]
        if self.settings.slurm.cluster in (None, "slurm") and missing:
            raise VomError(f"executor 'slurm' finds no SLURM here (no {' or '.join(missing)} on the PATH): run it "
                           "where jobs can be submitted, or set slurm.cluster=local to run them through submitit's "
                           "local executor")

    def _engine(self) -> Any:
        if getattr(self, "_executor", None) is None:
            self._executor = submitit_executor(self.settings)
        return self._executor

    def submit(self, step: Step, imports: list[str]) -> Any:
        engine = self._engine()
        engine.update_parameters(name=step.key.rsplit("/", 2)[-1])
        return engine.submit(run_step, step, imports)

    def wait(self, handles: list[Any], timeout: float) -> list[Any]:
        deadline = time.monotonic() + timeout
        while True:
            done = [job for job in handles if job.done()]
            if done or time.monotonic() >= deadline:
                return done
            time.sleep(0.25)

    def outcome(self, handle: Any, step: Step) -> StepOutcome:
        try:
            return handle.result()
        except Exception as err:  # submitit's FailedJobError / UncompletedJobError: killed, timed out
            return StepOutcome(step.key, False, error=f"slurm job {handle.job_id}: {first_line(err)}",
                               log=str(handle.paths.stderr))

    def cancel(self, handles: list[Any]) -> None:
        for job in handles:
            job.cancel(check=False)


def submitit_executor(settings: ExecutorSettings, max_num_timeout: int = 0) -> Any:
    """submitit's executor for the ``slurm`` keys: its files in ``slurm.folder`` (default
    ``OUT/submitit``), a job timed out or preempted requeued up to ``max_num_timeout`` times where
    what it runs can checkpoint."""
    submitit = require("submitit", "slurm", "executor 'slurm'")
    slurm = settings.slurm
    folder = slurm.folder or str(settings.folder / "submitit")
    cluster = "slurm" if slurm.cluster is None else slurm.cluster  # never submitit's silent local fallback
    executor = submitit.AutoExecutor(folder=f"{folder}/%j", cluster=cluster, slurm_max_num_timeout=max_num_timeout,
                                      local_max_num_timeout=max_num_timeout)
    executor.update_parameters(timeout_min=slurm.time_min, cpus_per_task=slurm.cpus_per_job,
                               mem_gb=slurm.mem_gb, slurm_partition=slurm.partition,
                               slurm_additional_parameters=dict(slurm.additional_parameters))
    return executor

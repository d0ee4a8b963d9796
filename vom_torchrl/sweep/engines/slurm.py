"""``executor: slurm``: trials as SLURM jobs with no barrier between them.

- A **grid** is one job array, one task per pending trial (several arrays where the grid is longer
  than the cluster's ``MaxArraySize``), ``slurm.array_parallelism`` tasks running at once (by
  default ``jobs``, what SLURM runs at once for a pipeline too).
- An **Optuna study** is that many worker jobs sharing one ``JournalStorage`` file: each asks a
  trial, trains it and tells the result until the study has its trials. No driver has to outlive
  the study, and several drivers given the same journal share one study.

The driver waits for its jobs and writes the table, but a killed driver stops none of them: they
finish on the cluster, and a rerun of ``vom sweep`` collects their records. A task timed out or
preempted is requeued (``max_failures`` times for a timeout) and resumes from its checkpoints.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import require
from vom_torchrl.io import atomic_write_text, read_manifest
from vom_torchrl.pipeline.executors import Executor, executor_settings, make_executor
from vom_torchrl.pipeline.executors.slurm import submitit_executor
from vom_torchrl.sweep.engines.base import SWEEP_ENGINES, SweepEngine
from vom_torchrl.sweep.engines.journal import JournalWorker, journal_path
from vom_torchrl.sweep.engines.requeue import Requeueable
from vom_torchrl.sweep.records import read_records, record_if_missing
from vom_torchrl.sweep.space import Label, trial_id
from vom_torchrl.sweep.stages import make_shared_stages
from vom_torchrl.sweep.trial import prepare_trial, unfinished_row
from vom_torchrl.sweep.trial_job import run_trial

#: SLURM's default MaxArraySize, where ``scontrol`` cannot say the cluster's
DEFAULT_MAX_ARRAY_SIZE = 1001
#: how often the driver looks at its jobs
POLL_S = 10.0


class TrialTask(Requeueable):
    """One trial as a submitit job; requeued after a timeout or preemption, it resumes from the
    trial's own checkpoints."""

    def __call__(self, config: Any, number: int, assignment: dict[str, Label], cpus: int) -> dict[str, Any]:
        return run_trial(config, number, assignment, cpus)


@SWEEP_ENGINES.register("slurm")
class SlurmEngine(SweepEngine):
    def check(self) -> None:
        self.settings = executor_settings(self.base, self.out)
        self.stage_executor: Executor = make_executor(self.settings)  # refuses a machine without SLURM
        if self.config.method == "optuna":
            require("optuna", "sweep", "method optuna")
            _check_writable(journal_path(self.config))

    @property
    def parallelism(self) -> int:
        return self.base.slurm.array_parallelism or self.base.jobs

    def run(self, rows: dict[str, dict]) -> None:
        if self.config.method == "optuna":
            workers = [(JournalWorker(), (self.config, index, self.base.slurm.cpus_per_job))
                       for index in range(min(self.parallelism, self.config.trials or 0))]
            self._wait(self._submit(workers, "optuna-worker"), rows, lambda job, args, error: None)
            return
        pending = list(self.pending_grid(rows))
        if not pending:
            return
        if self.config.share_stages:
            make_shared_stages([prepare_trial(self.config, self.space, n, a) for n, a in pending], self.out,
                               self.stage_executor, list(self.base.imports))
        tasks = [(TrialTask(), (self.config, number, assignment, self.base.slurm.cpus_per_job))
                 for number, assignment in pending]
        self._wait(self._submit(tasks, "trial"), rows, self._record_lost)

    def _submit(self, calls: list[tuple[Any, tuple]], name: str) -> list[tuple[Any, tuple]]:
        """``calls`` as job arrays of at most the cluster's ``MaxArraySize`` tasks."""
        engine = submitit_executor(self.settings, max_num_timeout=self.config.max_failures)
        engine.update_parameters(name=f"{self.out.name}-{name}", slurm_array_parallelism=self.parallelism)
        size = self.base.slurm.max_array_size or max_array_size()
        jobs: list[tuple[Any, tuple]] = []
        arrays = []
        for start in range(0, len(calls), size):
            chunk = calls[start:start + size]
            with engine.batch():
                submitted = [engine.submit(fn, *args) for fn, args in chunk]
            jobs.extend(zip(submitted, (args for _, args in chunk)))
            arrays.append([str(job.job_id) for job in submitted])
        self._note_arrays(name, arrays)
        return jobs

    def _note_arrays(self, name: str, arrays: list[list[str]]) -> None:
        """``OUT/slurm_jobs.json``: the arrays each call submitted, their job ids (to ``squeue`` or
        ``scancel`` them)."""
        path = self.out / "slurm_jobs.json"
        calls = read_manifest(path, "SLURM jobs record").get("calls", []) if path.is_file() else []
        calls.append({"jobs": name, "submitted": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "arrays": arrays})
        atomic_write_text(path, json.dumps({"calls": calls}, indent=2) + "\n")

    def _wait(self, jobs: list[tuple[Any, tuple]], rows: dict[str, dict], on_error: Any) -> None:
        """Until every job has ended, the table rewritten from the records as they appear."""
        waiting, delay = list(jobs), 0.5
        try:
            while waiting:
                ended = [(job, args) for job, args in waiting if job.done()]
                for job, args in ended:
                    waiting.remove((job, args))
                    try:
                        job.result()
                    except Exception as err:  # submitit's FailedJobError / UncompletedJobError
                        on_error(job, args, f"slurm job {job.job_id}: {first_line(err)}")
                rows.update(read_records(self.out, self.space.names))
                self.write(rows)
                if waiting:
                    time.sleep(delay)
                    delay = min(POLL_S, 2 * delay)  # quick for a short job, cheap for a long array
        except KeyboardInterrupt:
            raise VomError(f"interrupted: the {len(waiting)} SLURM jobs still queued or running go on; run the "
                           "sweep again to collect them") from None

    def _record_lost(self, job: Any, args: tuple, error: str) -> None:
        """A trial whose task ended without a record (killed, out of memory, out of requeues) is
        recorded as failed, for a rerun to retry."""
        _, number, assignment, _ = args
        row = unfinished_row(number, assignment, "failed", error)
        record_if_missing(self.out / "trials" / trial_id(assignment), row)


def max_array_size() -> int:
    """The cluster's ``MaxArraySize`` from ``scontrol show config``; SLURM's default where it cannot
    be read."""
    if shutil.which("scontrol") is None:
        return DEFAULT_MAX_ARRAY_SIZE
    try:
        text = subprocess.run(["scontrol", "show", "config"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return DEFAULT_MAX_ARRAY_SIZE
    for line in text.splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "MaxArraySize" and value.strip().isdigit():
            return max(2, int(value.strip()))  # task ids run 0..MaxArraySize-1
    return DEFAULT_MAX_ARRAY_SIZE


def _check_writable(path: Path) -> None:
    folder = path.parent
    while not folder.exists():
        folder = folder.parent
    if (path.exists() and not os.access(path, os.W_OK)) or not folder.is_dir() or not os.access(folder, os.W_OK):
        raise VomError(f"journal {path} is not writable: give journal= a path on a folder every worker can write")

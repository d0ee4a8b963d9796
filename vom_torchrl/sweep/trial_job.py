"""One trial run to its end in one process, wherever an engine puts it (a Ray Tune worker, a SLURM
array task, an Optuna journal worker): its pipeline's steps in this process at one CPU (on a local
executor of ``cpus`` workers above that), its dataset and embedding networks linked from their
owner, its record written in its folder.

A trial found finished (a requeued array task, a second driver) returns its record and trains
nothing; one cut off mid-run resumes from its pipeline's checkpoints, since the same point names
the same folder.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from vom_torchrl.io import folder_lock, read_manifest
from vom_torchrl.pipeline.executors import executor_settings
from vom_torchrl.pipeline.executors.in_process import InProcessExecutor
from vom_torchrl.pipeline.executors.local import LocalExecutor
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.records import RECORD, is_finished, write_record
from vom_torchrl.sweep.space import Label, Space
from vom_torchrl.sweep.stages import owners_lock, read_owners, shared_steps, write_owners
from vom_torchrl.sweep.trial import Trial, prepare_trial, trial_row


def run_trial(config: SweepConfig, number: int, assignment: dict[str, Label], cpus: int = 1) -> dict[str, Any]:
    """The trial's row, once its pipeline has run (or was found finished)."""
    space = Space(config.space)
    return run_prepared(prepare_trial(config, space, number, assignment), config, space, cpus)


def run_prepared(trial: Trial, config: SweepConfig, space: Space, cpus: int) -> dict[str, Any]:
    out, folder = Path(config.out), trial.pipeline.out
    if (folder / RECORD).is_file():
        record = read_manifest(folder / RECORD, "trial record")
        if is_finished(record):
            return record
    steps = trial.pipeline.steps()
    if config.share_stages:
        with owners_lock(out):
            owners = read_owners(out)
            steps = shared_steps(trial, owners, set())
            write_owners(out, owners)
    with folder_lock(folder, "pipeline folder"):
        trial.pipeline.start()
        keys = replace(trial.pipeline.config, executor="local", jobs=cpus, progress=False)
        settings = executor_settings(keys, folder)
        executor = InProcessExecutor(settings) if cpus == 1 else LocalExecutor(settings)
        result = executor.run(steps, list(trial.pipeline.config.imports))
        row = trial_row(trial, result, config, space)
        write_record(folder, row)
    return row

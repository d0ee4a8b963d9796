"""An Optuna study shared through a journal file (optuna's ``JournalStorage``): workers anywhere
that can write the file ask a trial, train it and tell its result, until the study has its
``trials``. The study is the sweep's, found by name in the journal, so any number of workers and
drivers share it.

A worker notes the trial it is on (``OUT/workers/N.json``); requeued after a timeout or
preemption, it takes that trial up again, whose folder resumes from its checkpoints, instead of
leaving it running in the study for ever.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal, cast

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import require
from vom_torchrl.io import atomic_write_text, waiting_lock
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.engines.requeue import Requeueable
from vom_torchrl.sweep.space import Space
from vom_torchrl.sweep.trial_job import run_trial

STUDY = "vom-sweep"


def journal_path(config: SweepConfig) -> Path:
    return Path(config.journal) if config.journal else Path(config.out) / "optuna.journal"


def study(config: SweepConfig, seed: int) -> Any:
    """The sweep's study in its journal, created by the first worker to come."""
    optuna = require("optuna", "sweep", "method optuna")
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path = journal_path(config)
    path.parent.mkdir(parents=True, exist_ok=True)
    storage = optuna.storages.JournalStorage(JournalFileBackend(str(path)))
    direction = cast(Literal["minimize", "maximize"], config.direction)  # SweepConfig checks it
    return optuna.create_study(study_name=STUDY, storage=storage, direction=direction, load_if_exists=True,
                               sampler=optuna.samplers.TPESampler(seed=seed))


class JournalWorker(Requeueable):
    """A submitit job: asks, trains and tells until the study is full; requeued, it takes up the
    trial it was on."""

    def __call__(self, config: SweepConfig, index: int, cpus: int) -> int:
        return work(config, index, cpus)


def work(config: SweepConfig, index: int, cpus: int) -> int:
    """Worker ``index``'s loop; returns the number of trials it told."""
    optuna = require("optuna", "sweep", "method optuna")
    space = Space(config.space)
    distributions = space.optuna_distributions()
    shared = study(config, config.sampler_seed + index)
    note = Path(config.out) / "workers" / f"{index}.json"
    told = 0
    while True:
        trial = _resumed(shared, note) or _ask(shared, config, distributions, note)
        if trial is None:
            return told
        assignment = {name: trial.params[name] for name in space.names}
        try:
            row = run_trial(config, trial.number, assignment, cpus)
        except VomError as err:
            row = {"status": "failed", "error": first_line(err)}
        state = optuna.trial.TrialState
        if row["status"] == "ok":
            shared.tell(trial.number, float(row["objective"]))
        else:
            shared.tell(trial.number, state=state.PRUNED if row["status"] == "stopped" else state.FAIL)
        note.unlink(missing_ok=True)
        told += 1


def _resumed(shared: Any, note: Path) -> Any:
    """The trial this worker was on when it was cut off, if the study still has it running."""
    if not note.is_file():
        return None
    number = json.loads(note.read_text()).get("trial")
    for trial in shared.get_trials(deepcopy=False):
        if trial.number == number and not trial.state.is_finished():
            return trial
    note.unlink()
    return None


def _ask(shared: Any, config: SweepConfig, distributions: dict[str, Any], note: Path) -> Any:
    """A new trial, or None once the study has ``trials`` (finished or under way); counted and
    asked under a lock beside the journal, so that workers asking at once do not overfill it."""
    journal = journal_path(config)
    with waiting_lock(journal.with_name(journal.name + ".ask.lock")):
        if len(shared.get_trials(deepcopy=False)) >= (config.trials or 0):
            return None
        trial = shared.ask(distributions)
        note.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(note, json.dumps({"trial": trial.number}) + "\n")
    return trial

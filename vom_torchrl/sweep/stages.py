"""Trials that agree on their dataset and embedding-network settings share them: the first such
trial (the owner) makes them and the others hard-link its files.

``OUT/stages.json`` maps each set of stage-1-2 settings to its owner's folder. It is found on disk,
not in a driver's memory, so a rerun with more trials, a second driver or a worker on another node
links what an earlier one made. Engines that run trials independently (Ray Tune, SLURM arrays,
Optuna journal workers) make the owners' stages first, as one graph on the pipeline's executor
(:func:`make_shared_stages`); a trial whose settings no one has made yet (an Optuna trial asked
mid-study) makes its own and takes ownership, ``stages.json`` read and written under a lock
(:func:`owners_lock`).
"""

from __future__ import annotations

import json
import os
import shutil
from contextlib import AbstractContextManager
from pathlib import Path

from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write_text, read_manifest, waiting_lock
from vom_torchrl.pipeline.executors import Executor
from vom_torchrl.pipeline.stages import DATASET
from vom_torchrl.pipeline.steps import Step, StepFailed
from vom_torchrl.sweep.trial import Trial

#: which trial folder makes each set of stage-1-2 settings
STAGES = "stages.json"


def stage_settings(trial: Trial) -> str:
    """What a trial's dataset and embedding networks are made with: trials that agree share them."""
    return json.dumps([trial.pipeline.dataset_settings(), {n: repr(c) for n, c in trial.pipeline.models.items()}],
                      sort_keys=True, default=str)


def read_owners(out: Path) -> dict[str, Path]:
    """The stage-1-2 owners recorded so far (``OUT/stages.json``)."""
    path = out / STAGES
    if not path.is_file():
        return {}
    record = read_manifest(path, "sweep stages record")
    if not all(isinstance(v, str) for v in record.values()):
        raise VomError(f"damaged sweep stages record {path}: every value must be a trial folder; delete it")
    return {settings: Path(folder) for settings, folder in record.items()}


def write_owners(out: Path, owners: dict[str, Path]) -> None:
    atomic_write_text(out / STAGES, json.dumps({k: str(v) for k, v in owners.items()}, indent=2, sort_keys=True)
                      + "\n")


def owners_lock(out: Path) -> AbstractContextManager[None]:
    """The lock on the sweep folder's shared records (``stages.json``, Tune's trial numbers):
    workers on several nodes update them."""
    return waiting_lock(out / ".stages.lock")


def is_made(owner: Path) -> bool:
    return (owner / f"{DATASET}.safetensors").is_file()


def shared_steps(trial: Trial, owners: dict[str, Path], graph: set[str]) -> list[Step]:
    """The trial's pipeline steps, its dataset and embedding networks those of the first trial
    with the same settings (the owner): linked once the owner has made them, in this ``graph`` or
    before it. An owner that has neither (it failed) hands the part to this trial, which
    ``owners`` then names."""
    steps = trial.pipeline.steps()
    settings = stage_settings(trial)
    owner = owners.get(settings)
    if owner is None or owner == trial.pipeline.out or not (is_made(owner) or str(owner / DATASET) in graph):
        owners[settings] = trial.pipeline.out
        return steps
    shared = []
    for step in steps:
        if is_stage_step(step):
            source = owner / Path(step.key).relative_to(trial.pipeline.out)
            needs = (str(source),) if str(source) in graph else ()
            step = Step(step.key, step.stage, link_stage_output, (source, Path(step.key)), needs=needs)
        shared.append(step)
    return shared


def is_stage_step(step: Step) -> bool:
    return step.stage == "dataset" or step.stage.startswith("opponent model")


def make_shared_stages(trials: list[Trial], out: Path, executor: Executor, imports: list[str]) -> None:
    """Before trials run independently: the dataset and embedding networks of every set of
    settings among ``trials`` that no owner has made, each made once, by its first trial, as one
    graph on ``executor``; ``stages.json`` names the owners."""
    with owners_lock(out):
        owners = read_owners(out)
        steps: list[Step] = []
        planned: set[str] = set()
        for trial in trials:
            settings = stage_settings(trial)
            if settings in planned or (settings in owners and is_made(owners[settings])):
                continue
            planned.add(settings)
            owners[settings] = trial.pipeline.out
            steps.extend(s for s in trial.pipeline.steps() if is_stage_step(s))
        write_owners(out, owners)
    if steps:
        result = executor.run(steps, imports)
        failed = [o for o in result.outcomes.values() if not o.ok]
        if failed:
            raise StepFailed(failed)


def link_stage_output(source: Path, target: Path) -> None:
    """A step: ``target``'s stage-1-2 files (``.safetensors``, ``.json``, ``.history.jsonl``) as hard
    links to ``source``'s (copies across file systems), each put in place atomically."""
    if target.with_suffix(".safetensors").is_file():
        return
    if not source.with_suffix(".safetensors").is_file():
        raise VomError(f"{source.with_suffix('.safetensors')}, which this trial shares, is missing: "
                       "the trial that makes it failed")
    for suffix in (".json", ".history.jsonl", ".safetensors"):  # the tensors last: they mark it done
        src = source.with_suffix(suffix)
        if not src.is_file():
            continue
        dst = target.with_suffix(suffix)
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = dst.with_name(f".{dst.name}.link")
        tmp.unlink(missing_ok=True)
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copy2(src, tmp)
        os.replace(tmp, dst)

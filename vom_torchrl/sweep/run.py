"""Run (or resume) a sweep: trials in batches of ``parallel_trials``, the jobs of a batch's trials
one graph on the pipeline's executor, a CSV row per trial as its batch ends.

The sweep folder is the record::

    OUT/sweep.yaml       the sweep as resolved (what this folder was asked to do)
    OUT/trials.csv       trial, id, status, objective, wall clock, job seconds, one column per dimension
    OUT/sweep.png        the summary figure
    OUT/stages.json      which trial folder makes each set of dataset and embedding-network settings
    OUT/trials/ID/       each trial's pipeline run folder (ID: a digest of its assignment)

Run again, the sweep skips the trials the CSV holds as finished; a trial cut off mid-batch has
the same assignment (a grid's point; for Optuna, the sampler is seeded by the number of finished
trials, so the same history asks the same trials) and so the same folder, where its pipeline
resumes from its checkpoints. A failed trial is recorded with its error; a grid retries it on
the next run.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import require
from vom_torchrl.io import atomic_write_text, folder_lock, read_manifest
from vom_torchrl.pipeline.config import pipeline_config
from vom_torchrl.pipeline.executors import executor_settings, make_executor
from vom_torchrl.pipeline.run import Pipeline, prepare
from vom_torchrl.pipeline.stages import DATASET
from vom_torchrl.pipeline.steps import GraphResult, Step, StepFailed
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.plot import plot_sweep
from vom_torchrl.sweep.space import Label, Space, trial_id

FIXED_COLUMNS = ["trial", "id", "status", "objective", "wall_clock_s", "job_seconds"]
#: which trial folder makes each set of stage-1-2 settings (``_read_owners``)
STAGES = "stages.json"


@dataclass
class Trial:
    number: int
    assignment: dict[str, Label]
    pipeline: Pipeline

    @property
    def id(self) -> str:
        return self.pipeline.out.name


def run_sweep(config: SweepConfig) -> Path:
    """Every trial the sweep still lacks; returns the path of ``trials.csv``."""
    space = Space(config.space)
    out = Path(config.out)
    base = pipeline_config(config.recipe, list(config.overrides))
    if "arms" not in space.names:  # else each trial's own arms are checked as it is prepared
        _objective_arm(config, base.arms)
    if config.method == "optuna":
        require("optuna", "sweep", "method optuna")
        space.optuna_distributions()  # a bad range stops here
    else:
        next(space.grid())  # a range in a grid stops here
    for number, assignment in enumerate(space.probes()):  # a bad value is refused before anything is written
        _trial(config, space, number, assignment, out)
    executor = make_executor(executor_settings(base, out))
    with folder_lock(out, "sweep folder"):
        _refuse_changed_sweep(out, config)
        atomic_write_text(out / "sweep.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
        rows = _read_rows(out / "trials.csv", space.names)
        owners = _read_owners(out)  # stage-1-2 settings -> the trial folder that makes them
        attempted: set[str] = set()  # a failed grid trial is retried once per run of the sweep, not in a loop
        while True:
            batch = _next_batch(config, space, rows, attempted)
            if not batch:
                break
            trials = [_trial(config, space, number, assignment, out) for number, assignment in batch]
            attempted.update(t.id for t in trials)
            steps: list[Step] = []
            for t in trials:
                steps.extend(_trial_steps(t, owners, {s.key for s in steps}) if config.share_stages
                             else t.pipeline.steps())
            if config.share_stages:
                _write_owners(out, owners)
            with ExitStack() as locks:
                for t in trials:
                    locks.enter_context(folder_lock(t.pipeline.out, "pipeline folder"))
                    t.pipeline.start()
                result = executor.run(steps, list(base.imports))
            for t in trials:
                rows[t.id] = _row(t, result, _objective_arm(config, t.pipeline.config.arms), space)
            _write_rows(out / "trials.csv", rows, space.names)
        plot_sweep(sorted(rows.values(), key=lambda r: int(r["trial"])), space.names, out / "sweep.png",
                   config.direction == "maximize",
                   f"{config.method} sweep, objective: {config.objective_arm or 'the first arm of each trial'}")
    return out / "trials.csv"


def _objective_arm(config: SweepConfig, arms: list[str]) -> str:
    """The arm whose return is the objective: ``objective_arm``, or the trial's first arm (a sweep
    may vary ``arms`` itself)."""
    arm = config.objective_arm or arms[0]
    if arm not in arms:
        raise VomError(f"objective_arm {arm!r} is not among the trials' arms ({', '.join(arms)})")
    return arm


def _refuse_changed_sweep(out: Path, config: SweepConfig) -> None:
    """A folder holds one sweep: what makes its trials (recipe, overrides, objective, method) may
    not change; the budget (trials, parallel_trials) may."""
    path = out / "sweep.yaml"
    if not path.is_file():
        return
    try:
        then = OmegaConf.to_container(OmegaConf.load(path))
    except (OmegaConfBaseException, yaml.YAMLError, ValueError, UnicodeDecodeError) as err:
        raise VomError(f"damaged sweep file {path}: {first_line(err)}; delete it (the trials' folders are "
                       "kept)") from None
    if not isinstance(then, dict):
        raise VomError(f"damaged sweep file {path}: it holds a {type(then).__name__}, not the sweep's keys; delete it")
    now = cast(dict[str, Any], OmegaConf.to_container(OmegaConf.structured(config)))  # a dataclass's: a dict
    changed = [k for k in ("recipe", "overrides", "method", "objective_arm", "direction", "space", "sampler_seed",
                           "share_stages") if then.get(k) != now.get(k)]
    if changed:
        raise VomError(f"{out} holds a sweep with other {', '.join(changed)}: give the sweep another out= or "
                       "delete that folder")


def _next_batch(config: SweepConfig, space: Space, rows: dict[str, dict],
                attempted: set[str]) -> list[tuple[int, dict[str, Label]]]:
    """The next ``parallel_trials`` trials the sweep still lacks."""
    if config.method == "grid":
        finished = {r["id"] for r in rows.values() if r["status"] == "ok"}
        todo: list[tuple[int, dict[str, Label]]] = []
        for number, assignment in enumerate(space.grid()):
            if config.trials is not None and number >= config.trials:
                break
            if trial_id(assignment) in finished | attempted:
                continue
            todo.append((number, assignment))
            if len(todo) == config.parallel_trials:
                break
        return todo
    return _ask_optuna(config, space, rows)


def _ask_optuna(config: SweepConfig, space: Space, rows: dict[str, dict]) -> list[tuple[int, dict[str, Label]]]:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    done = sorted(rows.values(), key=lambda r: int(r["trial"]))
    left = (config.trials or 0) - len(done)
    if left <= 0:
        return []
    distributions = space.optuna_distributions()
    # seeded by the history's length: the same finished trials ask the same next ones
    sampler = optuna.samplers.TPESampler(seed=config.sampler_seed + len(done))
    # SweepConfig checks it is one of the two (an OmegaConf structured config cannot hold a Literal)
    direction = cast(Literal["minimize", "maximize"], config.direction)
    study = optuna.create_study(direction=direction, sampler=sampler)
    for r in done:
        params = space.assignment_of(r)
        state = optuna.trial.TrialState.COMPLETE if r["status"] == "ok" else optuna.trial.TrialState.FAIL
        study.add_trial(optuna.trial.create_trial(params=params, distributions=distributions, state=state,
                                                  value=float(r["objective"]) if r["status"] == "ok" else None))
    batch = []
    for i in range(min(left, config.parallel_trials)):
        asked = study.ask(distributions)
        batch.append((len(done) + i, dict(asked.params)))
    return batch


def _trial(config: SweepConfig, space: Space, number: int, assignment: dict[str, Label], out: Path) -> Trial:
    folder = out / "trials" / trial_id(assignment)
    overrides = [*config.overrides, *space.overrides(assignment), f"out={json.dumps(str(folder))}", "progress=false"]
    try:
        pipeline = prepare(pipeline_config(config.recipe, overrides))
        _objective_arm(config, pipeline.config.arms)
    except VomError as err:
        raise VomError(f"trial {number} ({_describe(assignment)}): {err}") from None
    return Trial(number, assignment, pipeline)


def _describe(assignment: dict[str, Label]) -> str:
    return ", ".join(f"{k}={v}" for k, v in assignment.items())


def _stage_settings(trial: Trial) -> str:
    """What a trial's dataset and embedding networks are made with: trials that agree share them."""
    return json.dumps([trial.pipeline.dataset_settings(), {n: repr(c) for n, c in trial.pipeline.models.items()}],
                      sort_keys=True, default=str)


def _read_owners(out: Path) -> dict[str, Path]:
    """The stage-1-2 owners earlier calls recorded (``OUT/stages.json``): a rerun with more trials
    links to their dataset and embedding networks instead of training them again, and reads one
    file for it, not every finished trial's pipeline."""
    path = out / STAGES
    if not path.is_file():
        return {}
    record = read_manifest(path, "sweep stages record")
    if not all(isinstance(v, str) for v in record.values()):
        raise VomError(f"damaged sweep stages record {path}: every value must be a trial folder; delete it")
    return {settings: Path(folder) for settings, folder in record.items()}


def _write_owners(out: Path, owners: dict[str, Path]) -> None:
    atomic_write_text(out / STAGES, json.dumps({k: str(v) for k, v in owners.items()}, indent=2, sort_keys=True)
                      + "\n")


def _trial_steps(trial: Trial, owners: dict[str, Path], graph: set[str]) -> list[Step]:
    """The trial's pipeline steps, its dataset and embedding networks those of the first trial
    with the same settings (the owner): linked once the owner has made them, in this batch's
    ``graph`` or before it. An owner that has neither (it failed) hands the part to this trial."""
    steps = trial.pipeline.steps()
    settings = _stage_settings(trial)
    owner = owners.get(settings)
    made = owner is not None and (owner / f"{DATASET}.safetensors").is_file()
    if owner is None or owner == trial.pipeline.out or not (made or str(owner / DATASET) in graph):
        owners[settings] = trial.pipeline.out
        return steps
    shared = []
    for step in steps:
        if step.stage == "dataset" or step.stage.startswith("opponent model"):
            source = owner / Path(step.key).relative_to(trial.pipeline.out)
            needs = (str(source),) if str(source) in graph else ()
            step = Step(step.key, step.stage, link_stage_output, (source, Path(step.key)), needs=needs)
        shared.append(step)
    return shared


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


def _row(trial: Trial, result: GraphResult, arm: str, space: Space) -> dict[str, Any]:
    steps = trial.pipeline.steps()
    outcomes = [result.outcomes[s.key] for s in steps]
    started = min(o.started for o in outcomes)
    row: dict[str, Any] = {"trial": trial.number, "id": trial.id,
                           "wall_clock_s": f"{max(o.started + o.seconds for o in outcomes) - started:.1f}",
                           "job_seconds": f"{sum(o.seconds for o in outcomes):.1f}",
                           **{name: trial.assignment[name] for name in space.names}}
    try:
        trial.pipeline.finish(result)
    except StepFailed as err:
        return {**row, "status": "failed", "objective": "", "error": str(err)}
    returns = [result.value(cast(str, j.config.run_dir))["final_eval"]["eval/return_mean"]  # a job's: set
               for j in trial.pipeline.jobs if j.arm == arm]
    return {**row, "status": "ok", "objective": f"{sum(returns) / len(returns):.6g}", "error": ""}


def _read_rows(path: Path, dimensions: list[str]) -> dict[str, dict]:
    if not path.is_file():
        return {}
    try:
        rows = list(csv.DictReader(path.open(newline="")))
    except (OSError, csv.Error, UnicodeDecodeError) as err:
        raise VomError(f"cannot read {path}: {err}") from None
    missing = [c for c in (*FIXED_COLUMNS, *dimensions) if rows and c not in rows[0]]
    if missing:
        raise VomError(f"{path} lacks the columns {', '.join(missing)}: it was not written by this sweep")
    for line, row in enumerate(rows, start=2):
        damaged = not str(row.get("trial") or "").isdigit() or not row.get("id") or None in row.values()
        if damaged or row["status"] not in ("ok", "failed") or (row["status"] == "ok"
                                                               and not _is_number(row["objective"])):
            raise VomError(f"{path} line {line} is damaged (trial {row.get('trial')!r}, id {row.get('id')!r}): "
                           "delete the line, or the file, and run the sweep again")
    return {r["id"]: r for r in rows}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _write_rows(path: Path, rows: dict[str, dict], dimensions: list[str]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, [*FIXED_COLUMNS, *dimensions, "error"], extrasaction="ignore")
    writer.writeheader()
    for row in sorted(rows.values(), key=lambda r: int(r["trial"])):
        writer.writerow(row)
    atomic_write_text(path, buffer.getvalue())

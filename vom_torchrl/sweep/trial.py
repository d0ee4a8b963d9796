"""One trial of a sweep: the pipeline of one point of the space, prepared and checked, and the
row its outcome makes."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from vom_torchrl.errors import VomError
from vom_torchrl.pipeline.config import pipeline_config
from vom_torchrl.pipeline.run import Pipeline, prepare
from vom_torchrl.pipeline.steps import GraphResult, StepFailed
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.space import Label, Space, trial_id


@dataclass
class Trial:
    number: int
    assignment: dict[str, Label]
    pipeline: Pipeline

    @property
    def id(self) -> str:
        return self.pipeline.out.name


def prepare_trial(config: SweepConfig, space: Space, number: int, assignment: dict[str, Label]) -> Trial:
    """The trial's pipeline in ``OUT/trials/ID``, checked; a bad one refused in one line naming
    the trial."""
    folder = Path(config.out) / "trials" / trial_id(assignment)
    overrides = [*config.overrides, *space.overrides(assignment), f"out={json.dumps(str(folder))}", "progress=false"]
    try:
        pipeline = prepare(pipeline_config(config.recipe, overrides))
        objective_arm(config, pipeline.config.arms)
    except VomError as err:
        raise VomError(f"trial {number} ({describe(assignment)}): {err}") from None
    return Trial(number, assignment, pipeline)


def objective_arm(config: SweepConfig, arms: list[str]) -> str:
    """The arm whose return is the objective: ``objective_arm``, or the trial's first arm (a sweep
    may vary ``arms`` itself)."""
    arm = config.objective_arm or arms[0]
    if arm not in arms:
        raise VomError(f"objective_arm {arm!r} is not among the trials' arms ({', '.join(arms)})")
    return arm


def describe(assignment: dict[str, Label]) -> str:
    return ", ".join(f"{k}={v}" for k, v in assignment.items())


def objective_runs(trial: Trial, config: SweepConfig) -> list[str]:
    """The run folders whose final greedy return, averaged, is the trial's objective."""
    arm = objective_arm(config, trial.pipeline.config.arms)
    return [j.run_dir for j in trial.pipeline.jobs if j.arm == arm]


def trial_row(trial: Trial, result: GraphResult, config: SweepConfig, space: Space) -> dict[str, Any]:
    """The CSV row of a trial whose graph has run: ``ok`` with the objective, or ``failed`` with
    the first line of what failed."""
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
    returns = [result.value(run_dir)["final_eval"]["eval/return_mean"] for run_dir in objective_runs(trial, config)]
    return {**row, "status": "ok", "objective": f"{sum(returns) / len(returns):.6g}", "error": ""}


def unfinished_row(number: int, assignment: dict[str, Label], status: str, error: str,
                   seconds: float = 0.0) -> dict[str, Any]:
    """The row of a trial an engine ended without its graph's outcome: ``stopped`` by a
    scheduler, or ``failed`` where its worker died."""
    return cast(dict[str, Any], {"trial": number, "id": trial_id(assignment), "status": status, "objective": "",
                                 "wall_clock_s": f"{seconds:.1f}", "job_seconds": f"{seconds:.1f}",
                                 **assignment, "error": error})

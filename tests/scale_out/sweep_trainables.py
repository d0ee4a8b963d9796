"""Fake Ray Tune trainables for tests/scale_out/test_sweep_engines.py: scripted objectives, so that
what the scheduler and the retries do is known in advance. A module of its own, so that Ray's
workers import them by name."""

from __future__ import annotations

from pathlib import Path

from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.engines.tune import METRIC, trial_point
from vom_torchrl.sweep.records import write_record
from vom_torchrl.sweep.space import Space
from vom_torchrl.sweep.trial import unfinished_row

EVALUATIONS = 2  # the tiny recipe evaluates at 0 and 200 frames; the final greedy one is the third


def _finish(sweep: SweepConfig, number: int, assignment: dict, value: float) -> None:
    from ray import tune

    row = {**unfinished_row(number, assignment, "ok", ""), "objective": f"{value:.6g}"}
    write_record(Path(sweep.out) / "trials" / row["id"], row)
    tune.report({METRIC: value, "trial": number})


def last_trial_bad_early(params: dict, sweep: SweepConfig, offset: int) -> None:
    """Every trial improves evaluation by evaluation; the grid's last point is far worse from its
    first evaluation."""
    from ray import tune

    space = Space(sweep.space)
    number, assignment = trial_point(space, params, Path(sweep.out), offset)
    bad = number == space.size() - 1
    for i in range(EVALUATIONS):
        tune.report({METRIC: -100.0 if bad else float(i), "trial": number})
    _finish(sweep, number, assignment, -100.0 if bad else float(EVALUATIONS))


def fails_once(params: dict, sweep: SweepConfig, offset: int) -> None:
    """The first attempt of every trial raises; the retry finishes."""

    number, assignment = trial_point(Space(sweep.space), params, Path(sweep.out), offset)
    marker = Path(sweep.out) / f"attempted-{number}"
    if not marker.exists():
        marker.touch()
        raise RuntimeError("a worker lost on its first attempt")
    _finish(sweep, number, assignment, 1.0)


def quadratic(params: dict, sweep: SweepConfig, offset: int) -> None:
    """An objective of the point alone: the study's trials, told and asked, are all there is."""

    number, assignment = trial_point(Space(sweep.space), params, Path(sweep.out), offset)
    _finish(sweep, number, assignment, -(float(assignment["train.lr_actor"]) * 1e3 - 1.0) ** 2)

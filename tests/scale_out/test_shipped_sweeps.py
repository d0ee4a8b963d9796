"""Every shipped sweep file runs: its first trial, at a tiny budget that keeps its grid (fewer
frames, episodes and model steps, every dimension as shipped), through the local executor. The
files hold no engine keys, so the other engines add nothing per file: a grid on each engine is
test_sweep.py's, giving the local numbers."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from vom_torchrl.sweep.config import sweep_config
from vom_torchrl.sweep.run import run_sweep
from vom_torchrl.sweep.space import Space
from vom_torchrl.sweep.trial import prepare_trial

pytestmark = pytest.mark.slow  # no shared fixture: pytest-xdist spreads the cases over its workers

RECIPES = Path(__file__).resolve().parents[2] / "recipes"
#: what shrinks a trial: its budget, never a dimension of the space
TINY_BUDGET = ["dataset_episodes=4", "opponent_model.steps=5", "train.eval_episodes=2", "identification_episodes=10",
               "iicr_episodes=10", "train.time_limit_s=null"]


def _tiny(path: Path, out: Path) -> list[str]:
    """The tiny budget for the sweep's first trial: two of its batches, evaluated after each."""
    config = sweep_config(path, [f"out={out}", "trials=1"])
    first = next(Space(config.space).grid())
    batch = prepare_trial(config, Space(config.space), 0, first).pipeline.config.train.frames_per_batch
    return [f"out={out}", "trials=1", *TINY_BUDGET, f"train.total_frames={2 * batch}", f"train.eval_every={batch}",
            f"train.warmup_frames={batch}"]


@pytest.mark.parametrize("path", sorted(RECIPES.glob("sweep_*.yaml")), ids=lambda p: p.name)
def test_the_first_trial_of_every_shipped_sweep_runs_at_a_tiny_budget(path: Path, tmp_path: Path) -> None:
    table = run_sweep(sweep_config(path, _tiny(path, tmp_path / "sweep")))
    rows = list(csv.DictReader(table.open()))
    assert [(r["trial"], r["status"]) for r in rows] == [("0", "ok")], rows

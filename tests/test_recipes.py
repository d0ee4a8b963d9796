"""Every shipped recipe loads with its command's schema and passes its checks: a key renamed in the
code, or a value out of range, fails here rather than in a user's first run."""

from __future__ import annotations

from pathlib import Path

import pytest

from vom_torchrl.config import RECIPES, load_config
from vom_torchrl.crossplay.config import cross_play_config
from vom_torchrl.pipeline.config import pipeline_config
from vom_torchrl.sweep.config import sweep_config
from vom_torchrl.tour import TourConfig
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.loop import check_config
from vom_torchrl.training.pretrain_pool import pool_config


def _load(path: Path):
    name = path.stem
    if name.startswith("sweep_"):  # and the pipeline every trial runs
        sweep = sweep_config(path)
        return sweep, pipeline_config(sweep.recipe, sweep.overrides)
    if name.startswith("run_") or name == "thesis":
        return pipeline_config(path)
    if name == "cross_play":
        return cross_play_config(path)
    if name == "maddpg_pool":
        return pool_config(path, ["task=spread"])
    if name == "tour":
        return load_config(TourConfig(), path)
    config = load_config(TrainConfig(), path)
    check_config(config)
    return config


@pytest.mark.parametrize("path", sorted(RECIPES.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_recipe_loads(path: Path) -> None:
    assert _load(path) is not None


@pytest.mark.parametrize("path", sorted(RECIPES.glob("sweep_*.yaml")), ids=lambda p: p.name)
def test_every_value_of_every_shipped_sweep_makes_a_pipeline_that_can_run(path: Path, tmp_path: Path) -> None:
    """Each listed value, and each range's two ends, prepared as ``vom sweep`` prepares a trial
    (every arm's config checked), before anything would be submitted."""
    from vom_torchrl.sweep.run import _trial
    from vom_torchrl.sweep.space import Space

    sweep = sweep_config(path)
    space = Space(sweep.space)
    for number, assignment in enumerate(space.probes()):
        _trial(sweep, space, number, assignment, tmp_path / "sweep")
    assert not (tmp_path / "sweep").exists()

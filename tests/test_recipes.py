"""Every shipped recipe loads with its command's schema and passes its checks: a key renamed in the
code, or a value out of range, fails here rather than in a user's first run."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from vom_torchrl.config import RECIPES, load_config
from vom_torchrl.crossplay.config import CrossPlayConfig, cross_play_config
from vom_torchrl.pretraining.maddpg import pool_config
from vom_torchrl.pipeline.config import ARMS, PipelineConfig, pipeline_config
from vom_torchrl.pipeline.run import arm_config
from vom_torchrl.sweep.config import sweep_config
from vom_torchrl.tour import TourConfig
from vom_torchrl.train.run import check_config
from vom_torchrl.training.config import TrainConfig


def _load(path: Path):
    name = path.stem
    if name == "arms":  # every shipped arm over the quick default, checked as a run would check it
        pipeline = pipeline_config()
        return [check_config(arm_config(pipeline, arm)) for arm in ARMS]
    if name.startswith("sweep_"):  # and the pipeline every trial runs
        sweep = sweep_config(path)
        return sweep, pipeline_config(sweep.recipe, sweep.overrides)
    if name.startswith(("run_", "thesis")):  # pipeline recipes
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
    from vom_torchrl.sweep.space import Space
    from vom_torchrl.sweep.trial import prepare_trial

    sweep = sweep_config(path, [f"out={tmp_path / 'sweep'}"])
    space = Space(sweep.space)
    for number, assignment in enumerate(space.probes()):
        prepare_trial(sweep, space, number, assignment)
    assert not (tmp_path / "sweep").exists()


def _baseline(path: Path):
    """The config a recipe is layered on: its command's schema, the embedded default that command
    loads first, and the recipes it names with ``base:``; None for a sweep file (no config keys)."""
    name = path.stem
    base = (yaml.safe_load(path.read_text()) or {}).get("base")
    below = [path.parent / base] if base else []
    if name.startswith("sweep_") or name == "arms":  # no config keys: a sweep's space, arm definitions
        return None
    if name.startswith(("run_", "thesis")):  # pipeline recipes
        return PipelineConfig() if name == "run_quick" else pipeline_config(below[0] if below else None)
    if name == "cross_play":
        return CrossPlayConfig(train=pipeline_config().train)
    if name == "tour":
        return TourConfig()
    return load_config(TrainConfig(), below) if below else TrainConfig()


def _leaves(data: dict, prefix: str = "") -> dict[str, object]:
    """``a.b.c: value`` for every key of a recipe; a free-form mapping (variant settings, arm
    definitions) counts as one value."""
    out: dict[str, object] = {}
    for key, value in data.items():
        if isinstance(value, dict) and value and key not in ("variant_settings", "define_arms"):
            out.update(_leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def restated_keys(path: Path) -> list[str]:
    """The keys a recipe sets to the value they already have without it."""
    baseline = _baseline(path)
    if baseline is None:
        return []
    own = yaml.safe_load(path.read_text()) or {}
    own.pop("base", None)
    before = _leaves(OmegaConf.to_container(OmegaConf.structured(baseline)))
    return sorted(k for k, v in _leaves(own).items() if k in before and before[k] == v)


@pytest.mark.parametrize("path", sorted(RECIPES.glob("*.yaml")), ids=lambda p: p.name)
def test_no_recipe_restates_a_default(path: Path) -> None:
    """Dataclasses hold every default, each commented where it is defined; a recipe carries only
    what it changes, so that a default is written in one place."""
    assert restated_keys(path) == [], f"{path.name} restates its defaults"

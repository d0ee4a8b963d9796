"""Tiny training configs: a run of a few hundred frames takes about a second."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from vom_torchrl.training.config import TrainConfig

TINY = dict(
    num_envs=2, total_frames=400, frames_per_batch=50, warmup_frames=100, updates_per_batch=4,
    batch_size=32, replay_capacity=1000, depth=2, width=32, eval_every=200, eval_episodes=5,
    checkpoint_every=200, progress=False,
)


@pytest.fixture
def tiny(tmp_path: Path):
    def make(**overrides) -> TrainConfig:
        return replace(TrainConfig(**TINY), **{"run_dir": str(tmp_path / "run"), **overrides})

    return make

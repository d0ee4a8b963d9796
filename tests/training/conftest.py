"""Tiny training configs (a run of a few hundred frames takes about a second), and a tiny
opponent dataset with a VAE and a Grover model trained on it, shared by every test module here."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from vom_torchrl.data.opponent_dataset import collect_opponent_dataset
from vom_torchrl.envs import make_env
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponent_models.train import train_opponent_model
from vom_torchrl.opponents.reference import centroid_listener
from vom_torchrl.tasks import get_task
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


@pytest.fixture(scope="session")
def dataset():
    def factory(num_envs, ids, seed):
        return make_env("speaker_listener", "vmas", num_envs, seed=seed, opponent_id=ids)

    return collect_opponent_dataset(factory, get_task("speaker_listener"), "scripted", 5, 12, centroid_listener(),
                                    "centroid listener", held_out_fraction=0.25)


@pytest.fixture(scope="session")
def saved_models(dataset, tmp_path_factory):
    from vom_torchrl.opponent_models.store import save_opponent_model

    folder = tmp_path_factory.mktemp("models")
    paths = {}
    for kind in ("vae", "grover"):
        config = OpponentModelConfig(kind=kind, steps=20, width=16, z_dim=4, log_every=20)
        paths[kind] = save_opponent_model(folder / kind, train_opponent_model(dataset, config), dataset, config)
    return paths

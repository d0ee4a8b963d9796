"""Opponent trajectory datasets: collection, algorithm 1's triplets, storage and bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vom_torchrl.data.opponent_dataset import OpponentDataset, collect_opponent_dataset
from vom_torchrl.envs import make_env
from vom_torchrl.errors import VomError
from vom_torchrl.opponents.reference import centroid_listener
from vom_torchrl.tasks import get_task

SPEAKER_LISTENER = get_task("speaker_listener")


def _dataset(episodes: int = 5) -> OpponentDataset:
    def factory(num_envs, ids, seed):
        return make_env("speaker_listener", "vmas", num_envs, seed=seed, opponent_id=ids)

    return collect_opponent_dataset(factory, SPEAKER_LISTENER, "scripted", 5, episodes,
                                    centroid_listener(), "centroid listener", held_out_fraction=0.4)


def test_collection_and_split() -> None:
    data = _dataset()
    assert data.episodes.shape == (25, 25)
    assert data.episodes["opponent", "observation"].shape == (25, 25, 1, 3)
    train, held = data.split()
    assert len(held) == 10 and len(train) == 15
    assert torch.equal(held["opponent_id"][:, 0, 0].bincount(), torch.full((5,), 2))
    # each episode is one member's, from its first step
    assert (data.episodes["opponent_id"] == data.episodes["opponent_id"][:, :1]).all()
    assert data.episodes["is_init"][:, 0].all() and not data.episodes["is_init"][:, 1:].any()


def test_algorithm_one_triplets() -> None:
    data = _dataset()
    triplets = data.triplets(rounds=2, generator=torch.Generator().manual_seed(0))
    assert triplets.shape == (2 * 5 * 4, 3, 25)
    ids = triplets["opponent_id"][:, :, 0, 0]
    assert (ids[:, 0] == ids[:, 1]).all() and (ids[:, 0] != ids[:, 2]).all()
    train_obs = data.split()[0]["opponent", "observation"]
    assert all((train_obs == t).all(-1).all(-1).all(-1).any() for t in triplets[:, 0]["opponent", "observation"])


def test_save_load_and_bad_input(tmp_path: Path) -> None:
    data = _dataset(episodes=3)
    path = data.save(tmp_path / "sl")
    loaded = OpponentDataset.load(path, SPEAKER_LISTENER, pool="scripted")
    assert (loaded.episodes == data.episodes).all() and torch.equal(loaded.held_out, data.held_out)
    with pytest.raises(VomError, match="collected on speaker_listener, not spread"):
        OpponentDataset.load(path, get_task("spread"))
    with pytest.raises(VomError, match="against pool 'scripted', not 'maddpg'"):
        OpponentDataset.load(path, SPEAKER_LISTENER, pool="maddpg")
    with pytest.raises(VomError, match="opponent dataset file not found"):
        OpponentDataset.load(tmp_path / "missing", SPEAKER_LISTENER)
    path.write_bytes(b"garbage")
    with pytest.raises(VomError, match="corrupt opponent dataset"):
        OpponentDataset.load(path, SPEAKER_LISTENER)

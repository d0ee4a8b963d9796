"""The opponent-model stage separates the pool's speakers on held-out episodes, VAE and Grover."""

from __future__ import annotations

import pytest

from vom_torchrl.data.opponent_dataset import collect_opponent_dataset
from vom_torchrl.envs import make_env
from vom_torchrl.errors import VomError
from vom_torchrl.opponents.reference import centroid_listener
from vom_torchrl.training.opponent_model import OpponentModelConfig, train_opponent_model


@pytest.fixture(scope="module")
def dataset():
    def factory(num_envs, ids, seed):
        return make_env("speaker_listener", "vmas", num_envs, seed=seed, opponent_id=ids)

    return collect_opponent_dataset(factory, "speaker_listener", "scripted", 5, 12, centroid_listener(),
                                    "centroid listener", held_out_fraction=0.25)


@pytest.mark.parametrize("kind", ["vae", "grover"])
def test_separates_five_speakers(dataset, kind: str) -> None:
    config = OpponentModelConfig(kind=kind, steps=120, width=32, z_dim=4, lr=3e-3, log_every=60)
    model = train_opponent_model(dataset, config)
    untrained, last = model.history[0], model.history[-1]
    assert last["opponent_model/iicr_held_out"] < min(1.0, untrained["opponent_model/iicr_held_out"])


def test_unknown_kind(dataset) -> None:
    with pytest.raises(VomError, match="unknown opponent model kind 'lstm'"):
        train_opponent_model(dataset, OpponentModelConfig(kind="lstm"))

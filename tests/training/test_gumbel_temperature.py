"""The Gumbel-softmax temperature key: one value shared by the actor and its target copy, annealed
by frames collected (so a resumed run sets the same), and refused where it cannot apply."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vom_torchrl.errors import VomError
from vom_torchrl.modules import GumbelOneHot, GumbelTemperature
from vom_torchrl.train.run import check_config, train
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.logger import metric_series


def test_a_deep_copy_of_the_actor_samples_with_the_same_temperature() -> None:
    temperature = GumbelTemperature(1.0, end=0.1, anneal_frames=10)
    sampler = GumbelOneHot([4], temperature)
    target = copy.deepcopy(sampler)  # as TD3's target actor is made
    temperature.follow(10)
    assert target.temperature is sampler.temperature and float(target.temperature.value) == pytest.approx(0.1)


def test_the_default_temperature_draws_the_thesiss_samples() -> None:
    """A 0-d tensor of 1 draws exactly what the float 1 drew before the key existed."""
    logits = torch.randn(64, 5)
    with set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(3)
        ours = GumbelOneHot([5])(logits)
    torch.manual_seed(3)
    assert torch.equal(ours, torch.nn.functional.gumbel_softmax(logits, tau=1.0, hard=True))


def test_the_anneal_is_logged_by_frames_collected(tmp_path: Path) -> None:
    config = TrainConfig(run_dir=str(tmp_path / "run"), depth=2, width=16, num_envs=10, frames_per_batch=100,
                         total_frames=400, warmup_frames=100, updates_per_batch=2, batch_size=16, eval_every=200,
                         eval_episodes=5, checkpoint_every=200, progress=False, gumbel_temperature=1.0,
                         gumbel_temperature_end=0.5, gumbel_anneal_frames=200)
    train(config)
    frames, values = metric_series(tmp_path / "run" / "metrics.csv", "train/gumbel_temperature")
    assert frames == [100, 200, 300, 400] and values == pytest.approx([0.75, 0.5, 0.5, 0.5])


@pytest.mark.parametrize(("changes", "message"), [
    ({"gumbel_temperature": 0.0}, "gumbel_temperature"),
    ({"gumbel_temperature_end": 0.5}, "gumbel_anneal_frames"),
    ({"gumbel_temperature_end": -1.0, "gumbel_anneal_frames": 10}, "gumbel_temperature_end"),
    ({"learner": "discrete_sac", "gumbel_temperature": 0.5}, "learner discrete_sac has none"),
])
def test_a_temperature_that_cannot_apply_is_refused_in_one_line(changes, message) -> None:
    with pytest.raises(VomError, match=message) as err:
        check_config(TrainConfig(**changes))
    assert "\n" not in str(err.value)

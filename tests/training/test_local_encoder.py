"""The local encoder variants (``liam``, ``one_step``): they act without opponent data, share the
policy's replay, and train the encoder by the policy's gradient only when ``detach_embedding`` is
off; bad settings are refused naming the key."""

from __future__ import annotations

import pytest
import torch

from vom_torchrl.data.random_episodes import random_learner_episodes
from vom_torchrl.errors import VomError
from vom_torchrl.keys import OPPONENT, OPPONENT_ID
from vom_torchrl.train.run import check_config, learner_setup, resolve, variant_context
from vom_torchrl.training.config import TrainConfig

SMALL = {"width": 32, "decoder_width": 32, "decoder_depth": 2, "lr": 3e-3}


def _config(variant: str = "liam", **settings) -> TrainConfig:
    return TrainConfig(variant=variant, pool="cyclic3", depth=2, width=32, num_envs=10, batch_size=100,
                       replay_capacity=20_000, variant_settings={variant: {**SMALL, **settings}})


def _episodes(config: TrainConfig, episodes: int, seed: int):
    run = resolve(config)
    transforms = variant_context(run).env_transforms
    return list(random_learner_episodes(run.task, config.backend, run.pool, episodes, config.num_envs, transforms,
                                        seed=seed))


@pytest.mark.parametrize("variant", ["liam", "one_step"])
def test_the_acting_policy_reads_no_opponent_data(variant: str) -> None:
    """What acts at execution: the policy and what the variant adds to the env (the encoder and
    the previous action and reward); the env's own opponents are not the learner's to read."""
    config = _config(variant)
    setup = learner_setup(config)
    transforms = variant_context(resolve(config)).env_transforms()
    read = [*setup.policy.in_keys, *(k for t in transforms for k in t.in_keys)]
    opponent = [k for k in read if k == OPPONENT_ID or (isinstance(k, tuple) and k[0] == OPPONENT)]
    assert read and not opponent, opponent


@pytest.mark.parametrize(("detach", "moves"), [(True, False), (False, True)])
def test_the_policys_gradient_reaches_the_encoder_only_when_not_detached(detach: bool, moves: bool) -> None:
    """With both reconstruction weights at 0 only the policy's losses can move the encoder."""
    config = _config(detach_embedding=detach, observation_weight=0.0, action_weight=0.0)
    setup = learner_setup(config)
    policy, encoder_learner = setup.learners
    for chunk in _episodes(config, 40, seed=1):
        policy.store(chunk)
    before = [p.detach().clone() for p in encoder_learner.loss.encoder.parameters()]
    for i in range(3):
        policy.update(i)
        encoder_learner.update(i)
    after = list(encoder_learner.loss.encoder.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before)) == moves


@pytest.mark.parametrize(("settings", "message"), [
    ({"decoder_width": 0}, "variant_settings.liam.decoder_width must be at least 1"),
    ({"z_dim": 0}, "variant_settings.liam.z_dim must be at least 1"),
    ({"observation_weight": -0.5}, "variant_settings.liam.observation_weight must be at least 0"),
])
def test_bad_sizes_and_weights_are_refused_naming_the_key(settings, message) -> None:
    with pytest.raises(VomError, match=message):
        check_config(TrainConfig(variant="liam", variant_settings={"liam": settings}))


def test_detach_embedding_on_a_variant_without_an_encoder_is_refused() -> None:
    with pytest.raises(VomError, match="detach_embedding"):
        check_config(TrainConfig(variant="inference", variant_settings={"inference": {"detach_embedding": True}}))

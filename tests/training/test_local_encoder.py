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


@pytest.mark.slow
def test_liams_embedding_learns_what_the_speaker_saw() -> None:
    """A learning check on speaker-listener against ``cyclic3``: trained on random-learner episodes,
    the encoder's last-step embedding tells the speaker's goal colour (its observation, which the
    listener never sees) far above chance (1/3): a nearest-neighbour probe on held-out episodes
    reads it at 0.55 or more (0.68 measured). The action term is off: the speaker's
    symbol is in the listener's own observation, and copying it first holds the goal back for
    thousands of updates (docs/results.md, "What the local encoder learns")."""
    from sklearn.neighbors import KNeighborsClassifier

    from vom_torchrl.keys import OPPONENT_OBSERVATION
    from vom_torchrl.modules.opponent_model import encode_episodes

    torch.manual_seed(0)
    config = TrainConfig(variant="liam", pool="cyclic3", depth=2, width=32, num_envs=50, batch_size=800,
                         replay_capacity=100_000, variant_settings={"liam": {
                             **SMALL, "width": 64, "decoder_width": 64, "z_dim": 8, "action_weight": 0.0}})
    setup = learner_setup(config)
    policy, encoder_learner = setup.learners
    for chunk in _episodes(config, 2000, seed=1):
        policy.store(chunk)
    for i in range(750):
        encoder_learner.update(i)
    length = setup.episode_length
    z, goal = [], []
    for chunk in _episodes(config, 500, seed=7):
        for start in range(0, chunk.shape[1], length):
            episode = chunk[:, start:start + length]
            with torch.no_grad():
                z.append(encode_episodes(encoder_learner.loss.encoder, episode).get(("liam", "z"))[:, -1])
            goal.append(episode.get(OPPONENT_OBSERVATION)[:, -1, 0].argmax(-1))
    features, colours = torch.cat(z).flatten(1).numpy(), torch.cat(goal).numpy()
    half = len(colours) // 2
    accuracy = KNeighborsClassifier(15).fit(features[:half], colours[:half]).score(features[half:], colours[half:])
    assert accuracy >= 0.55, accuracy

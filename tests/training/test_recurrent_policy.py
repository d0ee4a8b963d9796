"""The recurrent actor and critics (``recurrent: true``): they compose with every variant's context,
train each memory by its own loss only, see in training what execution computed, act on the
learner's own data, resume exactly, and are refused where a learner has none."""

from __future__ import annotations

import pytest
import torch

from vom_torchrl.data.random_episodes import random_learner_episodes
from vom_torchrl.errors import VomError
from vom_torchrl.keys import OPPONENT, OPPONENT_ID
from vom_torchrl.train.run import check_config, learner_setup, resolve, train
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.loop import CHECKPOINT
from vom_torchrl.training.recurrent_policy import ACTOR_MEMORY, CRITIC_MEMORY

SMALL = dict(pool="cyclic3", depth=2, width=32, num_envs=10, batch_size=100, replay_capacity=20_000,
             recurrent=True, recurrent_width=8)


def _stored(config: TrainConfig, episodes: int = 20):
    """A policy learner of ``config`` with random-learner episodes in its replay."""
    setup = learner_setup(config)
    run = resolve(config)
    chunks = list(random_learner_episodes(run.task, config.backend, run.pool, episodes, config.num_envs,
                                          setup.env_transforms, seed=1))
    for chunk in chunks:
        setup.learners[0].store(chunk)
    return setup, chunks


def _memories(setup):
    actor_memory, critic_memory = setup.learners[0].loss.context_networks
    return actor_memory, critic_memory


@pytest.mark.parametrize("variant", ["nom", "oracle_id", "tom", "inference"])
def test_the_memories_join_every_variants_context(variant: str, saved_models) -> None:
    extra = {"opponent_model": str(saved_models["vae"]), "pool": "scripted"} if variant in ("tom", "inference") else {}
    settings = {"variant_settings": {"inference": {"depth": 3, "width": 16}}} if variant == "inference" else {}
    setup, _ = _stored(TrainConfig(**{**SMALL, **extra, **settings}, variant=variant))
    policy = setup.learners[0]
    assert {"actor_memory", "critic_memory"} <= {g.name for g in policy.groups}
    out = policy.update(0)
    assert torch.isfinite(out["loss_qvalue"]) and torch.isfinite(out["loss_actor"])
    # the memories are recomputed at every update, so the replay does not keep them
    assert not any(isinstance(k, tuple) and ACTOR_MEMORY in k for k in policy.keys)
    assert any(k.startswith("context_networks.") for k in policy.loss.state_dict())


def test_each_memory_is_trained_by_its_own_loss_alone() -> None:
    """The actor loss reaches the actor's memory (through the actor) and not the critics'; the critic
    loss reaches the critics' memory and not the actor's, whose next-step reading is a target's."""
    setup, _ = _stored(TrainConfig(**SMALL))
    policy = setup.learners[0]
    actor_memory, critic_memory = _memories(setup)
    batch = policy.replay.sample()
    for term, trained, untouched in (("loss_actor", actor_memory, critic_memory),
                                     ("loss_qvalue", critic_memory, actor_memory)):
        for p in [*actor_memory.parameters(), *critic_memory.parameters()]:
            p.grad = None
        policy.loss(policy.prepare(batch)).get(term).backward()
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in trained.parameters()), term
        assert all(p.grad is None or not p.grad.any() for p in untouched.parameters()), term


def test_training_reads_the_memory_that_execution_computed() -> None:
    """The actor's memory the env computed step by step equals the one recomputed on the stored
    episode from a zero state, with the same weights."""
    setup, chunks = _stored(TrainConfig(**SMALL))
    chunk = chunks[0][:, :setup.episode_length]
    relabel = setup.learners[0].prepare
    actor_context = next(c for c in relabel.contexts if c.z_key == (ACTOR_MEMORY, "z"))
    with torch.no_grad():
        recomputed = actor_context.annotate(chunk).get((ACTOR_MEMORY, "z"))
    torch.testing.assert_close(recomputed, chunk.get((ACTOR_MEMORY, "z")), rtol=1e-5, atol=1e-6)


def test_the_recurrent_policy_acts_on_the_learners_own_data() -> None:
    setup = learner_setup(TrainConfig(**SMALL))
    read = [*setup.policy.in_keys, *(k for t in setup.env_transforms() for k in t.in_keys)]
    assert (ACTOR_MEMORY, "z") in setup.policy.in_keys
    assert not [k for k in read if k == OPPONENT_ID or (isinstance(k, tuple) and k[0] == OPPONENT)]
    assert not any(isinstance(k, tuple) and CRITIC_MEMORY in k for k in read)


@pytest.mark.slow
def test_a_recurrent_run_resumes_exactly(tiny, tmp_path) -> None:
    def config(run: str, frames: int) -> TrainConfig:
        return tiny(pool="cyclic3", recurrent=True, recurrent_width=8, total_frames=frames, run_dir=str(tmp_path / run))

    train(config("straight", 400))
    train(config("resumed", 200))
    train(config("resumed", 400), resume=True)
    a = torch.load(tmp_path / "straight" / CHECKPOINT, weights_only=True)["learners"]["policy"]
    b = torch.load(tmp_path / "resumed" / CHECKPOINT, weights_only=True)["learners"]["policy"]
    memory = [k for k in a["loss"] if k.startswith("context_networks.")]
    assert memory and all(torch.equal(a["loss"][k], b["loss"][k]) for k in a["loss"])
    assert {"actor_memory", "critic_memory"} <= set(a["optimisers"])


def test_a_learner_without_a_recurrent_form_is_refused_in_one_line() -> None:
    with pytest.raises(VomError, match="recurrent: true builds gumbel_td3's recurrent actor and critics; "
                                       "learner discrete_sac has none") as err:
        check_config(TrainConfig(learner="discrete_sac", recurrent=True))
    assert "\n" not in str(err.value)

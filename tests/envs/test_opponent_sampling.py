"""The opponent-sampling transform: who plays when, under full, partial and automatic resets."""

from __future__ import annotations

import pytest
import torch

from vom_torchrl.envs import make_env


def _partial_reset(env, td, mask: list[bool]):
    td = td.clone()
    td["_reset"] = torch.tensor(mask).view(-1, 1)
    for key in env.reset_keys:
        if key != "_reset":  # mpe2 also carries per-group reset flags
            td[key] = td["_reset"].unsqueeze(-2).expand(td[key[:-1]].batch_size + (1,)).clone()
    return env.reset(td)


@pytest.mark.parametrize("backend", ["mpe2", "vmas"])
def test_ids_change_only_where_envs_reset(backend: str) -> None:
    env = make_env("speaker_listener", backend, num_envs=4, seed=0)
    td = env.reset()
    mask = [True, False, True, False]
    changed = torch.zeros(4, dtype=torch.bool)
    for _ in range(12):
        before = td["opponent_id"].clone()
        td = env.step(env.rand_action(td))["next"]
        td = _partial_reset(env, td, mask)
        after = td["opponent_id"]
        assert torch.equal(after[[1, 3]], before[[1, 3]])
        changed |= (after != before).flatten()
        # the reset envs start a new episode; the others go on
        assert td["is_init"].flatten().tolist() == mask
    assert changed[[0, 2]].all(), "reset envs should draw new opponents over 12 resets"


@pytest.mark.parametrize("backend", ["mpe2", "vmas"])
def test_ids_change_only_at_episode_starts_under_autoreset(backend: str) -> None:
    env = make_env("predator_prey", backend, num_envs=3, seed=5)
    td = env.rollout(100, break_when_any_done=False)
    ids, is_init = td["opponent_id"][..., 0], td["is_init"][..., 0]
    switched = torch.zeros_like(is_init)
    switched[:, 1:] = ids[:, 1:] != ids[:, :-1]
    assert not (switched & ~is_init).any()
    assert switched.any()


def test_fixed_id_and_distribution() -> None:
    env = make_env("spread", num_envs=4, opponent_id=3)
    assert (env.reset()["opponent_id"] == 3).all()
    env = make_env("spread", num_envs=4, opponent_id=[4, 3, 2, 1])
    assert env.reset()["opponent_id"].flatten().tolist() == [4, 3, 2, 1]
    env = make_env("spread", num_envs=8, opponent_probs=[0, 0, 0, 0.5, 0.5])
    ids = torch.cat([env.reset()["opponent_id"] for _ in range(10)])
    assert set(ids.flatten().tolist()) == {3, 4}


def test_uniform_sampling_covers_the_pool() -> None:
    env = make_env("spread", backend="vmas", num_envs=500, seed=0)
    counts = torch.bincount(env.reset()["opponent_id"].flatten(), minlength=5)
    assert counts.min() > 70, counts  # 100 expected per member


def test_keys_are_constructor_arguments() -> None:
    """As TorchRL's transforms: the entries written are the ones named, and specs say so (the
    opponents' action keeps the base env's name: the env reads it back as an input)."""
    from vom_torchrl.envs.make_env import group_map, multi_agent_env
    from vom_torchrl.envs.opponent_sampling import OpponentSampling
    from vom_torchrl.opponents.pool import OpponentPool
    from vom_torchrl.tasks import get_task

    pool = OpponentPool.shipped(get_task("speaker_listener"), "cyclic3")
    sampling = OpponentSampling(pool, opponent_id=1, opponent_id_key="who")
    env = multi_agent_env(pool.task, "vmas", 2, 0, "serial", group_map(pool.task), [sampling])
    td = env.rollout(3)
    assert (td["who"] == 1).all() and "opponent_id" not in td.keys()
    assert "who" in env.observation_spec.keys()


def test_embedding_sizes_come_from_the_encoder() -> None:
    from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
    from vom_torchrl.keys import OBSERVATION
    from vom_torchrl.modules.opponent_model import encoder_sizes, make_recurrent_encoder

    gaussian = make_recurrent_encoder([OBSERVATION], 3, z_dim=6, width=12, depth=4)
    point = make_recurrent_encoder([OBSERVATION], 3, z_dim=5, width=8, point=True)
    assert encoder_sizes(gaussian) == (6, 12) and encoder_sizes(point) == (5, 8)
    transform = OpponentEmbedding(gaussian)
    assert (transform.z_dim, transform.width) == (6, 12)

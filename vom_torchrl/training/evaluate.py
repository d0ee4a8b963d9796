"""Greedy evaluation: the same episodes every time, every pool member equally often."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vom_torchrl.envs.make_env import reseed
from vom_torchrl.keys import OPPONENT_ID, REWARD


def play_greedy(env: EnvBase, policy: TensorDictModuleBase, episode_length: int, seed: int) -> TensorDictBase:
    """``[sub-environments, T]`` greedy episodes of ``policy`` in ``env``, reseeded with ``seed``
    first: every greedy measure of the project (the curve, table 5.4, the IICR, ``vom eval``, the
    cross-play matrix) plays its episodes here."""
    reseed(env, seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(episode_length, policy, break_when_any_done=False)


def evaluate(
    env: EnvBase,
    policy: TensorDictModuleBase,
    episode_length: int,
    seed: int,
    reward_key: NestedKey = REWARD,
    id_key: NestedKey | None = OPPONENT_ID,
) -> dict[str, float]:
    """Mean greedy return over ``env``'s sub-environments, overall and per opponent id.

    A group's return is the mean over its agents (a team shares one reward).

    The env is reseeded first, so successive evaluations play the same initial states (common
    random numbers: curves compare policies, not luck).
    """
    rollout = play_greedy(env, policy, episode_length, seed)
    rewards = rollout["next", reward_key]
    returns = rewards.sum(1).flatten(1).mean(-1)
    metrics = {"eval/return_mean": returns.mean().item()}
    if id_key is None:
        return metrics
    ids = rollout[id_key][:, 0].flatten()
    for member in ids.unique().tolist():
        metrics[f"eval/return_opponent_{member}"] = returns[ids == member].mean().item()
    return metrics

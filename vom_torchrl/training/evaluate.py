"""Greedy evaluation: the same episodes every time, every pool member equally often."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vom_torchrl.envs.make_env import opponent_sampling


def reseed(env: EnvBase, seed: int) -> None:
    """Seed an env built by ``make_env``: its simulator and its opponent schedule."""
    env.set_seed(seed)
    opponent_sampling(env).seed(seed)


def evaluate(env: EnvBase, policy: TensorDictModuleBase, episode_length: int, seed: int) -> dict[str, float]:
    """Mean greedy return over ``env``'s sub-environments, overall and per opponent id.

    The env is reseeded first, so successive evaluations play the same initial states (common
    random numbers: curves compare policies, not luck).
    """
    reseed(env, seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(episode_length, policy, break_when_any_done=False)
    returns = rollout["next", "agent", "reward"].sum(1).flatten()
    ids = rollout["opponent_id"][:, 0].flatten()
    metrics = {"eval/return_mean": returns.mean().item()}
    for member in ids.unique().tolist():
        metrics[f"eval/return_opponent_{member}"] = returns[ids == member].mean().item()
    return metrics

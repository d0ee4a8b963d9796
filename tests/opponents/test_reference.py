"""Reference learners: the decoding listener beats the centroid listener, which beats random."""

from __future__ import annotations

import torch

from tests.opponents.policies import stand_still
from vom_torchrl.envs import make_env
from vom_torchrl.opponents import OpponentPool
from vom_torchrl.opponents.reference import (
    centroid_listener,
    code_partner,
    decoding_listener,
    fleeing_prey,
    uncovered_landmark_agent,
)
from vom_torchrl.tasks import get_task
from vom_torchrl.training.evaluate import evaluate


def _returns(task: str, policy, reward_key=("agent", "reward")) -> float:
    env = make_env(task, "vmas", num_envs=50, seed=0, opponent_id=[i % 5 for i in range(50)])
    return evaluate(env, policy, 25, seed=3, reward_key=reward_key)["eval/return_mean"]


def test_speaker_listener_floor_and_ceiling() -> None:
    pool = OpponentPool.shipped(get_task("speaker_listener"))
    env = make_env("speaker_listener", "vmas", num_envs=50, seed=0, opponent_id=[i % 5 for i in range(50)])
    torch.manual_seed(0)
    random = env.rollout(25, break_when_any_done=False)["next", "agent", "reward"].sum(1).mean().item()
    centroid = _returns("speaker_listener", centroid_listener())
    decoding = _returns("speaker_listener", decoding_listener(pool))
    assert random < centroid < decoding
    assert decoding - centroid > 4  # the code is worth knowing


def test_partners_for_pool_acceptance_do_their_job() -> None:
    assert _returns("predator_prey", fleeing_prey()) > _returns("predator_prey", stand_still) + 10
    assert _returns("spread", uncovered_landmark_agent()) > _returns("spread", stand_still) + 3
    codes = OpponentPool.shipped(get_task("double_speaker_listener")).params["code"]
    assert _returns("double_speaker_listener", code_partner(codes)) > -10

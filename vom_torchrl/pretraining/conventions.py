"""Conventions for learned pools: reward shaping that makes each MADDPG team play its own way.

Five MADDPG seeds can act differently and still be best answered by one policy (issue 30): on the
thesis's pools the oracle-id ceiling is level with NOM on spread. A pool rewards a model of its
members when they *require* different responses, so here each member's team is trained with its
own convention, added to the task's reward during pretraining only (the pool then plays, and the
learner is trained, on the task's own reward):

* spread: the team member's seed picks one landmark-assignment rule of the scripted pool
  (:data:`~vom_torchrl.opponents.scripted.ASSIGNMENT_RULES`, seed mod 5); each of agents 1-2 is
  rewarded for closeness to the landmark the rule gives it, and agent 0 (the learner's seat) for
  closeness to the one left over. The learner that replaces agent 0 then has to find the landmark
  that this team leaves it.

``convention_weight`` (a pretraining key) scales the shaping: ``r_i + w * (-distance_i)``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from vom_torchrl.errors import VomError
from vom_torchrl.opponents.scripted import ASSIGNMENT_RULES, assigned_landmarks

#: the tasks whose teams can be shaped, and what a member's convention is there
CONVENTIONS = {"spread": "landmark-assignment rule (seed mod 5)"}


def member_convention(task: str, seed: int) -> str:
    """What the team of ``seed`` is shaped toward, in words (the pool manifest's description)."""
    if task not in CONVENTIONS:
        raise VomError(f"convention_weight shapes the teams of {', '.join(CONVENTIONS)}; {task} has no convention")
    return f"landmark-assignment rule {ASSIGNMENT_RULES[seed % len(ASSIGNMENT_RULES)]!r}"


class LandmarkConvention(Transform):
    """Adds ``weight * -|landmark_i - pos_i|`` to each spread team agent's reward, landmark_i
    being what rule ``seed mod 5`` assigns agents 1-2 and the landmark left over for agent 0."""

    def __init__(self, seed: int, weight: float, observation_key: NestedKey, reward_key: NestedKey) -> None:
        super().__init__(in_keys=[observation_key], out_keys=[reward_key])
        self.rule, self.weight = seed % len(ASSIGNMENT_RULES), weight

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        obs = next_tensordict.get(self.in_keys[0])  # [*B, 3, 18]: agent_0, agent_1, agent_2
        targets = assigned_landmarks(obs[..., 1:, :])[self.rule]  # [*B, 2]
        left = 3 - targets.sum(-1, keepdim=True)  # the rules give agents 1-2 two distinct landmarks
        landmark = torch.cat([left, targets], -1)  # [*B, 3]
        relative = obs[..., 4:10].unflatten(-1, (3, 2))  # each agent's landmarks, relative to it
        gap = relative.gather(-2, landmark[..., None, None].expand(*landmark.shape, 1, 2)).squeeze(-2)
        reward = next_tensordict.get(self.out_keys[0])
        return next_tensordict.set(self.out_keys[0], reward - self.weight * gap.norm(dim=-1, keepdim=True))

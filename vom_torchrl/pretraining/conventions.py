"""Conventions for learned pools: reward shaping that makes each MADDPG team play its own way.

Five MADDPG seeds can act differently and still be best answered by one policy (issue 30): on the
thesis's pools the oracle-id ceiling is level with NOM on spread and predator-prey. A pool rewards
a model of its members when they *require* different responses, so here each member's team is
trained with its own convention, added to the task's reward during pretraining only (the pool then
plays, and the learner is trained, on the task's own reward). The member's seed picks its
convention among the scripted pool's (seed mod 5):

* spread: a landmark-assignment rule (:data:`~vom_torchrl.opponents.scripted.ASSIGNMENT_RULES`);
  each of agents 1-2 is rewarded for closeness to the landmark the rule gives it, and agent 0 (the
  learner's seat) for closeness to the one left over. The learner that replaces agent 0 then has to
  find the landmark that this team leaves it.
* predator-prey: a pursuit strategy (:data:`~vom_torchrl.opponents.scripted.PURSUIT_STRATEGIES`);
  each predator is rewarded for closeness to the point the strategy gives it (the prey, a point
  ahead of it, a place on a ring around it, a post), so the prey faces another pursuit per member.

``convention_weight`` (a pretraining key) scales the shaping: ``r_i + w * (-distance_i)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from vom_torchrl.errors import VomError
from vom_torchrl.opponents.scripted import ASSIGNMENT_RULES, PURSUIT_STRATEGIES, pursuit_targets, team_landmarks
from vom_torchrl.registry import Registry


class ConventionShaping(Transform):
    """Adds ``weight * -distance_i`` to each team agent's reward, ``distance_i`` being how far agent
    i is from where convention ``seed mod 5`` wants it (:meth:`distances`)."""

    def __init__(self, seed: int, weight: float, observation_key: NestedKey, reward_key: NestedKey) -> None:
        super().__init__(in_keys=[observation_key], out_keys=[reward_key])
        self.rule, self.weight = seed % 5, weight

    def distances(self, obs: torch.Tensor) -> torch.Tensor:
        """``[*B, n]``: each team agent's distance from where the convention wants it."""
        raise NotImplementedError

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        distance = self.distances(next_tensordict.get(self.in_keys[0]))
        reward = next_tensordict.get(self.out_keys[0])
        return next_tensordict.set(self.out_keys[0], reward - self.weight * distance[..., None])


class LandmarkConvention(ConventionShaping):
    """spread: agents 1-2 to the landmarks of assignment rule ``seed mod 5``, agent 0 to the one left."""

    def distances(self, obs: torch.Tensor) -> torch.Tensor:  # [*B, 3, 18]: agent_0, agent_1, agent_2
        targets = team_landmarks(obs[..., 1, :])[self.rule]  # [*B, 2], from agent_1's view alone
        left = 3 - targets.sum(-1, keepdim=True)  # one view: the rule gives agents 1-2 two distinct landmarks
        landmark = torch.cat([left, targets], -1)  # [*B, 3]
        relative = obs[..., 4:10].unflatten(-1, (3, 2))  # each agent's landmarks, relative to it
        gap = relative.gather(-2, landmark[..., None, None].expand(*landmark.shape, 1, 2)).squeeze(-2)
        return gap.norm(dim=-1)


class PursuitConvention(ConventionShaping):
    """predator-prey: each predator to its target under pursuit strategy ``seed mod 5``."""

    def distances(self, obs: torch.Tensor) -> torch.Tensor:  # [*B, 3, 16]: the three predators
        return pursuit_targets(obs)[self.rule].norm(dim=-1)  # targets are relative to each predator


@dataclass(frozen=True)
class Convention:
    """A task's conventions: the shaping, and the names of the five it picks from."""

    shaping: Callable[[int, float, NestedKey, NestedKey], ConventionShaping]
    kind: str
    names: tuple[str, ...]


CONVENTIONS: Registry[Convention] = Registry.of("convention", {
    "spread": Convention(LandmarkConvention, "landmark-assignment rule", ASSIGNMENT_RULES),
    "predator_prey": Convention(PursuitConvention, "pursuit strategy", PURSUIT_STRATEGIES),
})


def get_convention(task: str) -> Convention:
    if task not in CONVENTIONS:
        raise VomError(f"convention_weight shapes the teams of {', '.join(CONVENTIONS)}; {task} has no convention")
    return CONVENTIONS[task]


def member_convention(task: str, seed: int) -> str:
    """What the team of ``seed`` is shaped toward, in words (the pool manifest's description)."""
    convention = get_convention(task)
    return f"{convention.kind} {convention.names[seed % len(convention.names)]!r}"

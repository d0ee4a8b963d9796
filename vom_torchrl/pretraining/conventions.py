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

* predator-prey, ``convention=territory``: a region each team keeps out of
  (:data:`TERRITORIES`: a quadrant of the arena, or its centre); each predator pays for how deep
  inside it stands. Pursuit strategies measured a gap of 9% at best (docs/diverse-pools.md): every
  team still chases, and one way of fleeing answers them all. A team that leaves one region alone
  gives the prey a refuge of its own, which is where a best response goes and the others' do not.

``convention_weight`` (a pretraining key) scales the shaping: ``r_i + w * (-distance_i)``;
``convention`` picks among a task's families (default: its first).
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


#: predator-prey's regions a territory team keeps out of: four quadrants of the arena and its centre
TERRITORIES = ("north_east", "north_west", "south_west", "south_east", "centre")
#: the quadrants' signs (x, y), in the order of :data:`TERRITORIES`; the centre is a disc
_QUADRANT_SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))
CENTRE_RADIUS = 0.5


class TerritoryConvention(ConventionShaping):
    """predator-prey: each predator pays for how deep it stands inside region ``seed mod 5`` of
    :data:`TERRITORIES` (0 outside it): into a quadrant, the lesser of its two coordinates' depths;
    into the centre, how far inside the disc of :data:`CENTRE_RADIUS`."""

    def distances(self, obs: torch.Tensor) -> torch.Tensor:  # [*B, 3, 16]: the three predators
        pos = obs[..., 2:4]  # absolute positions
        if self.rule == len(_QUADRANT_SIGNS):
            return (CENTRE_RADIUS - pos.norm(dim=-1)).clamp(min=0)
        signs = torch.tensor(_QUADRANT_SIGNS[self.rule], dtype=pos.dtype, device=pos.device)
        return (pos * signs).clamp(min=0).amin(-1)


@dataclass(frozen=True)
class Convention:
    """A family of conventions: the shaping, and the names of the five it picks from."""

    shaping: Callable[[int, float, NestedKey, NestedKey], ConventionShaping]
    kind: str
    names: tuple[str, ...]


#: each task's convention families, the first its default
CONVENTIONS: Registry[dict[str, Convention]] = Registry.of("convention", {
    "spread": {"landmarks": Convention(LandmarkConvention, "landmark-assignment rule", ASSIGNMENT_RULES)},
    "predator_prey": {"pursuit": Convention(PursuitConvention, "pursuit strategy", PURSUIT_STRATEGIES),
                      "territory": Convention(TerritoryConvention, "territory kept out of", TERRITORIES)},
})


def get_convention(task: str, family: str | None = None) -> Convention:
    """Task ``task``'s convention family ``family`` (None: its first)."""
    if task not in CONVENTIONS:
        raise VomError(f"convention_weight shapes the teams of {', '.join(CONVENTIONS)}; {task} has no convention")
    families = CONVENTIONS[task]
    if family is None:
        return next(iter(families.values()))
    if family not in families:
        raise VomError(f"convention must be one of {', '.join(families)} on {task}, got {family!r}")
    return families[family]


def member_convention(task: str, family: str | None, seed: int) -> str:
    """What the team of ``seed`` is shaped toward, in words (the pool manifest's description)."""
    convention = get_convention(task, family)
    return f"{convention.kind} {convention.names[seed % len(convention.names)]!r}"

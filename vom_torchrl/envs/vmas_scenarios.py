"""VMAS twins of the four thesis scenarios in :mod:`vom_torchrl.envs.mpe2_scenarios`.

A task means the same thing on both backends: same agents in the same order, same observation
layout, same action vector (mpe2's ``[no-op, -x, +x, -y, +y] + comm``), same rewards, same reset
distribution and the same physics, so a policy trained on one backend can be evaluated on the
other and the backend-agreement test can drive both from one state with one action sequence.

VMAS differs from mpe2 in four places, each undone here:

* it integrates velocity before position (semi-implicit Euler); :class:`MpeWorld` restores
  mpe2's order (position with the old velocity, then damping, then force);
* it only pushes entities apart once they overlap; mpe2's soft contact acts at every distance,
  so :class:`MpeWorld` drops the broad-phase cull and the cut-off;
* its continuous-action parser cuts the communication part at ``world.dim_p`` instead of at the
  agent's action size, which garbles comm for any agent whose movement part is not 2 wide (ours
  is 5, the speaker's 0); our agents are therefore silent to VMAS and carry their symbols inside
  ``action.u``, where :class:`MpeDynamics` splits them off;
* its stock MPE ports draw one goal for all sub-environments; ours keep a goal per
  sub-environment in :attr:`TwinScenario.goals`.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np
import torch
from torch import Tensor
from vmas.simulator.core import Agent, Entity, Landmark, Sphere, World
from vmas.simulator.dynamics.common import Dynamics
from vmas.simulator.environment import Environment
from vmas.simulator.scenario import BaseScenario
from vmas.simulator.utils import ScenarioUtils, TorchUtils

from vom_torchrl.registry import Registry
from vom_torchrl.tasks import MOVE_ACTIONS, THESIS_SYMBOLS, TaskSpec

#: mpe2's action sensitivity (force per unit action) for agents whose ``accel`` is None.
DEFAULT_ACCEL = 5.0
#: mpe2's world constants: time step, damping, soft-contact stiffness and margin.
DT = 0.1
DAMPING = 0.25
CONTACT_FORCE = 100.0
CONTACT_MARGIN = 1e-3
#: Stock ``simple_spread`` has a 2-wide comm channel its silent agents observe (always zeros).
_SPREAD_DIM_C = 2


class MpeDynamics(Dynamics):
    """mpe2's continuous action, read from ``action.u`` (movement, then comm).

    Every entry is clipped to [0, 1] first, as mpe2's ``ClipOutOfBoundsWrapper`` clips its Box
    actions, so any vector in the VMAS action spec moves the twin as it would move the mpe2 agent.
    """

    def __init__(self, movable: bool, n_symbols: int, accel: float) -> None:
        super().__init__()
        self.movable = movable
        self.n_symbols = n_symbols
        self.accel = accel

    @property
    def needed_action_size(self) -> int:
        return MOVE_ACTIONS * self.movable + self.n_symbols

    def process_action(self) -> None:
        u = self.agent.action.u.clamp(0.0, 1.0)
        if self.movable:
            move = torch.stack((u[:, 2] - u[:, 1], u[:, 4] - u[:, 3]), dim=-1)
            self.agent.state.force = move * self.accel
        if self.n_symbols:
            self.agent.action.c = u[:, MOVE_ACTIONS * self.movable :]


class MpeAgent(Agent):
    """An agent that speaks through its action vector, with ``state.c`` as mpe2 keeps it.

    VMAS sees every such agent as silent (so it neither appends nor mis-slices a comm part); a
    speaking agent (``n_symbols > 0``) still gets a ``state.c``, which VMAS zeroes on reset and
    :class:`MpeWorld` sets to the action's symbols after each step.
    """

    def __init__(
        self,
        name: str,
        size: float,
        *,
        movable: bool = True,
        n_symbols: int = 0,
        collide: bool = False,
        accel: float | None = None,
        max_speed: float | None = None,
        adversary: bool = False,
        color: tuple[float, float, float] = (0.25, 0.25, 0.25),
    ) -> None:
        # mpe2's agents: round, never rotating, with no VMAS communication and unit action ranges
        super().__init__(
            name=name, shape=Sphere(radius=size), movable=movable, rotatable=False, collide=collide,
            max_speed=max_speed, adversary=adversary, color=color, silent=True, u_range=1.0, u_multiplier=1.0,
            dynamics=MpeDynamics(movable, n_symbols, DEFAULT_ACCEL if accel is None else accel),
        )
        self.n_symbols = n_symbols

    def _spawn(self, dim_c: int, dim_p: int) -> None:
        super()._spawn(dim_c, dim_p)
        if self.n_symbols:
            self.state.c = torch.zeros(self.batch_dim, self.n_symbols, device=self.device)


class MpeWorld(World):
    """A VMAS world whose physics step is mpe2's ``World.step``."""

    def __init__(self, batch_dim: int, device: torch.device) -> None:
        super().__init__(
            batch_dim,
            device,
            dt=DT,
            substeps=1,
            drag=DAMPING,
            dim_c=0,
            collision_force=CONTACT_FORCE,
            contact_margin=CONTACT_MARGIN,
        )

    def step(self) -> None:
        super().step()
        # mpe2's update_agent_state: the utterance is the last comm action
        for agent in self.agents:
            if agent.state.c is not None:
                agent.state.c = agent.action.c

    def collides(self, a: Entity, b: Entity) -> bool:
        """No broad-phase distance cull: mpe2's soft contact pushes at every distance."""
        return a is not b and a.collides(b) and b.collides(a) and (a.movable or b.movable)

    def _get_constraint_forces(
        self,
        pos_a: Tensor,
        pos_b: Tensor,
        dist_min: Any,
        force_multiplier: float,
        attractive: bool = False,
    ) -> tuple[Tensor, Tensor]:
        """mpe2's contact force ``F * delta/dist * k*softplus((dist_min - dist)/k)``, never cut off."""
        if attractive:
            return super()._get_constraint_forces(pos_a, pos_b, dist_min, force_multiplier, attractive)
        delta = pos_a - pos_b
        dist = torch.linalg.vector_norm(delta, dim=-1)
        k = self._contact_margin
        penetration = torch.logaddexp(torch.zeros_like(dist), (dist_min - dist) / k) * k
        safe_dist = torch.where(dist > 0, dist, 1e-8)
        force = force_multiplier * delta / safe_dist.unsqueeze(-1) * penetration.unsqueeze(-1)
        # coincident centres have no direction to push along (mpe2 would divide by zero)
        force = torch.where((dist < 1e-6).unsqueeze(-1), 0.0, force)
        return force, -force

    def _integrate_state(self, entity: Entity, substep: int) -> None:
        """mpe2's order: position with the old velocity, then damping, force, speed clamp."""
        if not entity.movable:
            return
        state = entity.state
        pos = state.pos + state.vel * self.dt
        vel = state.vel * (1 - self._drag) + self.forces_dict[entity] / entity.mass * self.dt
        if entity.max_speed is not None:
            vel = TorchUtils.clamp_with_norm(vel, entity.max_speed)
        state.pos = pos
        state.vel = vel


class TwinScenario(BaseScenario):
    """What the four twins share: the world, mpe2's uniform reset and per-env goal landmarks.

    ``goals[env, i]`` is the landmark agent ``i`` wants its partner to reach (mpe2's
    ``agent.goal_b``), -1 where agent ``i`` has none; it is a tensor because every sub-environment
    draws its own goal.
    """

    #: mpe2's fixed landmark colours; a goal's colour is what a speaker observes.
    landmark_colors: tuple[tuple[float, float, float], ...] = ()
    #: Indices of the agents that get a goal landmark at reset.
    goal_agents: tuple[int, ...] = ()
    #: Half-width of the square landmarks are spawned in (mpe2: 1, obstacles 0.9).
    landmark_range = 1.0

    def __init__(self, n_symbols: int = THESIS_SYMBOLS) -> None:
        super().__init__()
        self.n_symbols = n_symbols

    @abstractmethod
    def agents(self) -> list[MpeAgent]:
        """The scenario's agents, in mpe2's order (VMAS keeps the order it is given)."""

    @abstractmethod
    def landmarks(self) -> list[Landmark]:
        """The scenario's landmarks, in mpe2's order."""

    def make_world(self, batch_dim: int, device: torch.device, **kwargs: Any) -> World:
        ScenarioUtils.check_kwargs_consumed(kwargs)
        world = MpeWorld(batch_dim, device)
        for agent in self.agents():
            world.add_agent(agent)
        for landmark in self.landmarks():
            world.add_landmark(landmark)
        self.goals = torch.full((batch_dim, len(world.agents)), -1, dtype=torch.long, device=device)
        self.colors = torch.tensor(self.landmark_colors, dtype=torch.float32, device=device).reshape(-1, 3)
        return world

    def reset_world_at(self, env_index: int | None = None) -> None:
        # VMAS has already zeroed velocities, actions and utterances at env_index
        for i in self.goal_agents:
            self.goals[self._rows(env_index), i] = self._randint(len(self.world.landmarks), env_index)
        for agent in self.world.agents:
            agent.set_pos(self._uniform(1.0, env_index), batch_index=env_index)
        for landmark in self.world.landmarks:
            landmark.set_pos(self._uniform(self.landmark_range, env_index), batch_index=env_index)

    def _rows(self, env_index: int | None) -> slice | int:
        return slice(None) if env_index is None else env_index

    def _batch(self, env_index: int | None) -> tuple[int, ...]:
        return (self.world.batch_dim,) if env_index is None else ()

    def _uniform(self, half_width: float, env_index: int | None) -> Tensor:
        shape = (*self._batch(env_index), self.world.dim_p)
        return torch.empty(shape, device=self.world.device).uniform_(-half_width, half_width)

    def _randint(self, high: int, env_index: int | None) -> Tensor:
        return torch.randint(high, self._batch(env_index), device=self.world.device)

    def goal_pos(self, i: int) -> Tensor:
        """Position of agent ``i``'s goal landmark in every sub-environment."""
        landmarks = torch.stack([lm.state.pos for lm in self.world.landmarks], dim=1)
        return landmarks[torch.arange(self.world.batch_dim, device=self.world.device), self.goals[:, i]]

    def goal_color(self, i: int) -> Tensor:
        return self.colors[self.goals[:, i]]

    def landmark_offsets(self, agent: Agent) -> list[Tensor]:
        return [lm.state.pos - agent.state.pos for lm in self.world.landmarks]


class SpeakerListenerScenario(TwinScenario):
    """Stock speaker-listener: an immobile speaker sees the goal colour, the listener moves."""

    landmark_colors = ((0.65, 0.15, 0.15), (0.15, 0.65, 0.15), (0.15, 0.15, 0.65))
    goal_agents = (0,)

    def agents(self) -> list[MpeAgent]:
        return [
            MpeAgent("speaker_0", 0.075, movable=False, n_symbols=self.n_symbols),
            MpeAgent("listener_0", 0.075),
        ]

    def landmarks(self) -> list[Landmark]:
        return [
            Landmark(f"landmark {i}", shape=Sphere(0.04), collide=False, color=color)
            for i, color in enumerate(self.landmark_colors)
        ]

    def observation(self, agent: Agent) -> Tensor:
        speaker, _ = self.world.agents
        if agent is speaker:
            return self.goal_color(0)
        return torch.cat([agent.state.vel, *self.landmark_offsets(agent), speaker.state.c], dim=-1)

    def reward(self, agent: Agent) -> Tensor:
        listener = self.world.agents[1]
        return -torch.sum(torch.square(listener.state.pos - self.goal_pos(0)), dim=-1)


class DoubleSpeakerListenerScenario(TwinScenario):
    """Stock ``simple_reference``: each agent sees its partner's goal colour; both speak and move.

    The reward is mpe2's with ``local_ratio=0``: both agents get the mean of the two partners'
    distances to their goals.
    """

    landmark_colors = ((0.75, 0.25, 0.25), (0.25, 0.75, 0.25), (0.25, 0.25, 0.75))
    goal_agents = (0, 1)

    def agents(self) -> list[MpeAgent]:
        return [MpeAgent(f"agent_{i}", 0.05, n_symbols=self.n_symbols) for i in range(2)]

    def landmarks(self) -> list[Landmark]:
        return [
            Landmark(f"landmark {i}", shape=Sphere(0.05), collide=False, color=color)
            for i, color in enumerate(self.landmark_colors)
        ]

    def observation(self, agent: Agent) -> Tensor:
        i = self.world.agents.index(agent)
        partner = self.world.agents[1 - i]
        return torch.cat(
            [agent.state.vel, *self.landmark_offsets(agent), self.goal_color(i), partner.state.c], dim=-1
        )

    def reward(self, agent: Agent) -> Tensor:
        a0, a1 = self.world.agents
        d0 = torch.linalg.vector_norm(a1.state.pos - self.goal_pos(0), dim=-1)
        d1 = torch.linalg.vector_norm(a0.state.pos - self.goal_pos(1), dim=-1)
        return -(d0 + d1) / 2


def _is_collision(a: Entity, b: Entity) -> Tensor:
    dist = torch.linalg.vector_norm(a.state.pos - b.state.pos, dim=-1)
    return dist < a.shape.radius + b.shape.radius


def _bound_penalty(x: Tensor) -> Tensor:
    """simple_tag's ``bound``: nothing inside 0.9, linear to 1, then exponential capped at 10."""
    return torch.where(
        x < 0.9,
        torch.zeros_like(x),
        torch.where(x < 1.0, (x - 0.9) * 10, torch.clamp(torch.exp(2 * x - 2), max=10.0)),
    )


class PredatorPreyScenario(TwinScenario):
    """Stock ``simple_tag``: 3 predators (adversary_0-2), 1 faster prey (agent_0), 2 obstacles."""

    landmark_range = 0.9

    def agents(self) -> list[MpeAgent]:
        predators = [
            MpeAgent(
                f"adversary_{i}",
                0.075,
                collide=True,
                accel=3.0,
                max_speed=1.0,
                adversary=True,
                color=(0.85, 0.35, 0.35),
            )
            for i in range(3)
        ]
        prey = MpeAgent("agent_0", 0.05, collide=True, accel=4.0, max_speed=1.3, color=(0.35, 0.85, 0.35))
        return [*predators, prey]

    def landmarks(self) -> list[Landmark]:
        return [Landmark(f"landmark {i}", shape=Sphere(0.2), collide=True) for i in range(2)]

    def observation(self, agent: Agent) -> Tensor:
        others = [o for o in self.world.agents if o is not agent]
        return torch.cat(
            [agent.state.vel, agent.state.pos, *self.landmark_offsets(agent)]
            + [o.state.pos - agent.state.pos for o in others]
            + [o.state.vel for o in others if not o.adversary],
            dim=-1,
        )

    def reward(self, agent: Agent) -> Tensor:
        predators = [a for a in self.world.agents if a.adversary]
        prey = [a for a in self.world.agents if not a.adversary]
        if agent.adversary:
            return 10.0 * torch.stack([_is_collision(p, a).float() for p in prey for a in predators]).sum(0)
        caught = torch.stack([_is_collision(a, agent).float() for a in predators]).sum(0)
        return -10.0 * caught - _bound_penalty(agent.state.pos.abs()).sum(dim=-1)


class SpreadScenario(TwinScenario):
    """Stock ``simple_spread`` with the thesis's shared reward (see the mpe2 ``SpreadScenario``)."""

    def agents(self) -> list[MpeAgent]:
        return [MpeAgent(f"agent_{i}", 0.15, collide=True, color=(0.35, 0.35, 0.85)) for i in range(3)]

    def landmarks(self) -> list[Landmark]:
        return [Landmark(f"landmark {i}", shape=Sphere(0.05), collide=False) for i in range(3)]

    def observation(self, agent: Agent) -> Tensor:
        others = [o for o in self.world.agents if o is not agent]
        silent_comm = torch.zeros(self.world.batch_dim, _SPREAD_DIM_C * len(others), device=self.world.device)
        return torch.cat(
            [agent.state.vel, agent.state.pos, *self.landmark_offsets(agent)]
            + [o.state.pos - agent.state.pos for o in others]
            + [silent_comm],
            dim=-1,
        )

    def reward(self, agent: Agent) -> Tensor:
        agents = self.world.agents
        agent_pos = torch.stack([a.state.pos for a in agents], dim=1)
        landmark_pos = torch.stack([lm.state.pos for lm in self.world.landmarks], dim=1)
        dists = torch.linalg.vector_norm(agent_pos[:, :, None] - landmark_pos[:, None], dim=-1)
        collisions = sum(_is_collision(a, b).float() for i, a in enumerate(agents) for b in agents[i + 1 :])
        return -dists.min(dim=1).values.sum(dim=-1) - collisions


_SCENARIOS: Registry[type[TwinScenario]] = Registry.of("VMAS scenario", {
    "speaker_listener": SpeakerListenerScenario,
    "double_speaker_listener": DoubleSpeakerListenerScenario,
    "predator_prey": PredatorPreyScenario,
    "spread": SpreadScenario,
})


def make_scenario(task: TaskSpec, n_symbols: int = THESIS_SYMBOLS) -> BaseScenario:
    """The VMAS twin of a task's mpe2 scenario (``n_symbols`` only matters where agents speak)."""
    return _SCENARIOS.lookup(task.name)(n_symbols)


def get_state(env: Environment, env_index: int = 0) -> dict[str, np.ndarray]:
    """One sub-environment's state, as :func:`vom_torchrl.envs.mpe2_scenarios.get_state` gives it."""
    world = env.world
    return {
        "agent_pos": _stack([a.state.pos[env_index] for a in world.agents]),
        "agent_vel": _stack([a.state.vel[env_index] for a in world.agents]),
        "landmark_pos": _stack([lm.state.pos[env_index] for lm in world.landmarks]),
        "goal": env.scenario.goals[env_index].cpu().numpy().astype(np.int64),
    }


def set_state(env: Environment, state: dict[str, np.ndarray], env_index: int = 0) -> None:
    """Put one sub-environment into ``state`` (from either backend's ``get_state``), utterances cleared."""
    world = env.world
    for agent, pos, vel in zip(world.agents, state["agent_pos"], state["agent_vel"]):
        agent.set_pos(_tensor(pos, world), batch_index=env_index)
        agent.set_vel(_tensor(vel, world), batch_index=env_index)
        if agent.state.c is not None:
            agent.state.c[env_index] = 0.0
    for landmark, pos in zip(world.landmarks, state["landmark_pos"]):
        landmark.set_pos(_tensor(pos, world), batch_index=env_index)
    env.scenario.goals[env_index] = torch.as_tensor(state["goal"], dtype=torch.long, device=world.device)


def _stack(rows: list[Tensor]) -> np.ndarray:
    return torch.stack(rows).cpu().numpy().astype(np.float64)


def _tensor(value: np.ndarray, world: World) -> Tensor:
    return torch.as_tensor(np.asarray(value), dtype=torch.float32, device=world.device)

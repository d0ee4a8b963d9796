"""The four thesis scenarios on mpe2's ``SimpleEnv``.

Speaker-listener and double speaker-listener are stock mpe2 scenarios with the number of
communication symbols as a parameter (the thesis uses 5; stock mpe2 uses 3 and 10). With 3 symbols
the speaker-listener is step-for-step the stock ``simple_speaker_listener_v4`` (a test checks it).
Predator-prey is stock ``simple_tag``; spread is stock ``simple_spread`` with the thesis's reward,
the same for all agents. Every env takes continuous actions, in mpe2's layout
``[no-op, -x, +x, -y, +y] + comm``: a concatenation of one-hot heads is a valid continuous action
and moves an agent exactly as the matching discrete action would, so the learner view can feed
one-hot actions to mpe2 and to VMAS alike.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from mpe2._mpe_utils.simple_env import SimpleEnv, make_env
from mpe2.simple_reference.simple_reference import Scenario as _StockReference
from mpe2.simple_speaker_listener.simple_speaker_listener import Scenario as _StockSpeakerListener
from mpe2.simple_spread.simple_spread import Scenario as _StockSpread
from mpe2.simple_tag.simple_tag import Scenario as _StockTag
from pettingzoo.utils.conversions import aec_to_parallel

from vom_torchrl.tasks import EPISODE_LENGTH, THESIS_SYMBOLS, TaskSpec


class _SymbolCount:
    """Mixin: a stock communication scenario with ``n_symbols`` symbols instead of its own."""

    def __init__(self, n_symbols: int = THESIS_SYMBOLS) -> None:
        self.n_symbols = n_symbols

    def make_world(self) -> Any:
        world = super().make_world()  # type: ignore[misc]
        world.dim_c = self.n_symbols
        return world


class SpeakerListenerScenario(_SymbolCount, _StockSpeakerListener):
    """Stock speaker-listener with ``n_symbols`` communication symbols."""


class DoubleSpeakerListenerScenario(_SymbolCount, _StockReference):
    """Stock ``simple_reference`` with ``n_symbols`` symbols; both agents speak and listen."""


class PredatorPreyScenario(_StockTag):
    """Stock ``simple_tag``: 3 predators (adversary_0-2), 1 faster prey (agent_0), 2 obstacles."""


class SpreadScenario(_StockSpread):
    """Stock ``simple_spread`` (3 agents, 3 landmarks) with one shared reward.

    The thesis gives every agent the same reward: minus the sum over landmarks of the distance to
    the closest agent, minus one for every colliding pair of agents.
    """

    def reward(self, agent: Any, world: Any) -> float:
        return self.shared_reward(world)

    def shared_reward(self, world: Any) -> float:
        collisions = sum(
            self.is_collision(a, b)
            for i, a in enumerate(world.agents)
            for b in world.agents[i + 1 :]
        )
        return float(self.global_reward(world)) - float(collisions)


def make_scenario(task: TaskSpec, n_symbols: int = THESIS_SYMBOLS) -> Any:
    """The mpe2 scenario object of a task."""
    name = task.name
    if name == "speaker_listener":
        return SpeakerListenerScenario(n_symbols)
    if name == "double_speaker_listener":
        return DoubleSpeakerListenerScenario(n_symbols)
    if name == "predator_prey":
        return PredatorPreyScenario()
    return SpreadScenario()


# local_ratio=0 makes double speaker-listener's reward the thesis's: the mean of both agents' distances.
_LOCAL_RATIO = {"double_speaker_listener": 0.0}


class ScenarioEnv(SimpleEnv):
    """An mpe2 ``SimpleEnv`` over one of our scenarios, with continuous (one-hot compatible) actions."""

    metadata = {**SimpleEnv.metadata, "name": "vom_scenario"}

    def __init__(
        self,
        task: TaskSpec,
        n_symbols: int = THESIS_SYMBOLS,
        max_cycles: int = EPISODE_LENGTH,
        render_mode: str | None = None,
    ) -> None:
        scenario = make_scenario(task, n_symbols)
        world = scenario.make_world()
        super().__init__(
            scenario=scenario,
            world=world,
            max_cycles=max_cycles,
            render_mode=render_mode,
            continuous_actions=True,
            local_ratio=_LOCAL_RATIO.get(task.name),
        )
        self.metadata = {**self.metadata, "name": f"vom_{task.name}"}
        self.task = task.name


def parallel_env(
    task: TaskSpec,
    n_symbols: int = THESIS_SYMBOLS,
    max_cycles: int = EPISODE_LENGTH,
    render_mode: str | None = None,
) -> Any:
    """A PettingZoo ``ParallelEnv`` of a task, wrapped as mpe2 wraps its own environments."""
    aec = make_env(ScenarioEnv)(
        task=task, n_symbols=n_symbols, max_cycles=max_cycles, render_mode=render_mode
    )
    return aec_to_parallel(aec)


def world_of(env: Any) -> Any:
    """The mpe2 ``World`` behind any wrapping of a :class:`ScenarioEnv`."""
    return env.unwrapped.world


def get_state(world: Any) -> dict[str, np.ndarray]:
    """The physical state of a world: positions, velocities and goal landmark indices.

    The same dictionary drives a VMAS twin (:func:`vom_torchrl.envs.vmas_scenarios.set_state`), which
    is how the backend-agreement test starts both simulators in one state.
    """
    goals = [
        world.landmarks.index(agent._goal_b) if getattr(agent, "_goal_b", None) is not None else -1
        for agent in world.agents
    ]
    return {
        "agent_pos": np.stack([a.state.p_pos for a in world.agents]).astype(np.float64),
        "agent_vel": np.stack([a.state.p_vel for a in world.agents]).astype(np.float64),
        "landmark_pos": np.stack([lm.state.p_pos for lm in world.landmarks]).astype(np.float64),
        "goal": np.asarray(goals, dtype=np.int64),
    }


def set_state(world: Any, state: dict[str, np.ndarray]) -> None:
    """Put a world into ``state`` (as returned by :func:`get_state`), goal colours included."""
    for agent, pos, vel in zip(world.agents, state["agent_pos"], state["agent_vel"]):
        agent.state.p_pos = np.array(pos, dtype=np.float64)
        agent.state.p_vel = np.array(vel, dtype=np.float64)
        agent.state.c = np.zeros(world.dim_c)
    for landmark, pos in zip(world.landmarks, state["landmark_pos"]):
        landmark.state.p_pos = np.array(pos, dtype=np.float64)
    for agent, goal in zip(world.agents, state["goal"]):
        if goal >= 0:
            agent.goal_b = world.landmarks[int(goal)]
            # speaker-listener colours the listener with its goal; double s-l colours the partner
            agent.goal_a.color = agent.goal_b.color + (
                np.array([0.45, 0.45, 0.45]) if agent.goal_a.silent else 0.0
            )

"""The four tasks of the thesis (chapter 5) as data: who the learner is, who the opponents are, dims.

Everything above this floor (envs, pools, recipes) reads a :class:`TaskSpec` instead of hard-coding
agent names or sizes, so a pool or env that does not fit its task is caught by comparing specs.
"""

from __future__ import annotations

from dataclasses import dataclass

from vom_torchrl.registry import Registry

#: Discrete movement actions, in mpe2's order: no-op, -x, +x, -y, +y.
MOVE_ACTIONS = 5
#: Communication symbols where the thesis has them (stock mpe2 uses 3 and 10).
THESIS_SYMBOLS = 5
#: Episode length of every thesis task.
EPISODE_LENGTH = 25


@dataclass(frozen=True)
class TaskSpec:
    """One task as the learner sees it.

    ``learner_action_heads`` and ``opponent_action_heads`` list the one-hot heads that an action
    concatenates, e.g. ``(5, 5)`` for move + communicate in double speaker-listener.
    """

    name: str
    description: str
    learner: str
    opponents: tuple[str, ...]
    learner_obs_dim: int
    opponent_obs_dim: int
    learner_action_heads: tuple[int, ...]
    opponent_action_heads: tuple[int, ...]
    episode_length: int = EPISODE_LENGTH

    @property
    def learner_action_dim(self) -> int:
        return sum(self.learner_action_heads)

    @property
    def opponent_action_dim(self) -> int:
        return sum(self.opponent_action_heads)

    @property
    def n_opponents(self) -> int:
        return len(self.opponents)

    @property
    def agents(self) -> tuple[str, ...]:
        """All agents in the scenario's order."""
        return tuple(sorted((self.learner, *self.opponents), key=_AGENT_ORDER[self.name].index))


_AGENT_ORDER: dict[str, tuple[str, ...]] = {
    "speaker_listener": ("speaker_0", "listener_0"),
    "double_speaker_listener": ("agent_0", "agent_1"),
    "predator_prey": ("adversary_0", "adversary_1", "adversary_2", "agent_0"),
    "spread": ("agent_0", "agent_1", "agent_2"),
}

TASKS: Registry[TaskSpec] = Registry.of("task", {
    spec.name: spec
    for spec in (
        TaskSpec(
            name="speaker_listener",
            description="we are the listener; the speaker sees the goal colour and sends one of 5 symbols",
            learner="listener_0",
            opponents=("speaker_0",),
            learner_obs_dim=2 + 6 + THESIS_SYMBOLS,
            opponent_obs_dim=3,
            learner_action_heads=(MOVE_ACTIONS,),
            opponent_action_heads=(THESIS_SYMBOLS,),
        ),
        TaskSpec(
            name="double_speaker_listener",
            description="both agents speak and listen; we are agent_0, the opponent is agent_1",
            learner="agent_0",
            opponents=("agent_1",),
            learner_obs_dim=2 + 6 + 3 + THESIS_SYMBOLS,
            opponent_obs_dim=2 + 6 + 3 + THESIS_SYMBOLS,
            learner_action_heads=(MOVE_ACTIONS, THESIS_SYMBOLS),
            opponent_action_heads=(MOVE_ACTIONS, THESIS_SYMBOLS),
        ),
        TaskSpec(
            name="predator_prey",
            description="we are the (faster) prey; three predators chase us around two obstacles",
            learner="agent_0",
            opponents=("adversary_0", "adversary_1", "adversary_2"),
            learner_obs_dim=2 + 2 + 4 + 6,
            opponent_obs_dim=2 + 2 + 4 + 6 + 2,
            learner_action_heads=(MOVE_ACTIONS,),
            opponent_action_heads=(MOVE_ACTIONS,),
        ),
        TaskSpec(
            name="spread",
            description="three agents cover three landmarks; we are agent_0, agents 1-2 are the opponent team",
            learner="agent_0",
            opponents=("agent_1", "agent_2"),
            learner_obs_dim=2 + 2 + 6 + 4 + 4,
            opponent_obs_dim=2 + 2 + 6 + 4 + 4,
            learner_action_heads=(MOVE_ACTIONS,),
            opponent_action_heads=(MOVE_ACTIONS,),
        ),
    )
})


def get_task(name: str | TaskSpec) -> TaskSpec:
    """Look a task up by name, with an error that lists the known ones; a ``TaskSpec`` is its own
    answer, so a caller that resolved the task once passes the object down."""
    if isinstance(name, TaskSpec):
        return name
    return TASKS.lookup(name)

"""Every tensordict key the library reads or writes, in one place (the bottom floor).

The learner is the group ``agent`` (TorchRL's multi-agent layout, a group of one), the opponents the
group ``opponent``; ``opponent_id`` says which pool member plays each sub-environment and
``is_init`` marks episode starts. Modules, losses and transforms take keys as arguments whose
defaults come from here, so renaming one is one line.
"""

from __future__ import annotations

from tensordict.utils import NestedKey

LEARNER = "agent"
OPPONENT = "opponent"

OBSERVATION: NestedKey = (LEARNER, "observation")
ACTION: NestedKey = (LEARNER, "action")
LOGITS: NestedKey = (LEARNER, "logits")
REWARD: NestedKey = (LEARNER, "reward")
#: what a variant conditions the actor and critics on besides the observation
CONTEXT: NestedKey = (LEARNER, "context")
#: the recurrent policy's memory of the episode so far, as the actor (or the critics) read it
MEMORY: NestedKey = (LEARNER, "memory")
#: the learner's previous action and reward, for the inference network (thesis 4.4)
PREV_ACTION: NestedKey = (LEARNER, "prev_action")
PREV_REWARD: NestedKey = (LEARNER, "prev_reward")
#: what a network that acts at execution may read, by name: the learner's own data only (thesis 4.4)
LOCAL_INPUTS: dict[str, NestedKey] = {"observation": OBSERVATION, "action": PREV_ACTION, "reward": PREV_REWARD}

OPPONENT_OBSERVATION: NestedKey = (OPPONENT, "observation")
OPPONENT_ACTION: NestedKey = (OPPONENT, "action")
OPPONENT_REWARD: NestedKey = (OPPONENT, "reward")
OPPONENT_ID = "opponent_id"
IS_INIT = "is_init"

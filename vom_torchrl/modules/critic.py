"""The critic ``Q(o, a, context)``; the loss makes the twins."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey

from vom_torchrl.modules.actor import ACTION, OBSERVATION
from vom_torchrl.modules.networks import THESIS_DEPTH, THESIS_WIDTH, ConcatMLP

STATE_ACTION_VALUE: NestedKey = ("agent", "state_action_value")


def make_critic(
    obs_dim: int,
    action_dim: int,
    context_keys: Sequence[NestedKey] = (),
    context_dim: int = 0,
    depth: int = THESIS_DEPTH,
    width: int = THESIS_WIDTH,
    obs_keys: Sequence[NestedKey] = (OBSERVATION,),
    action_keys: Sequence[NestedKey] = (ACTION,),
) -> TensorDictModule:
    """One critic network; ``GumbelTD3Loss`` stacks ``num_qvalue_nets`` independent copies.

    ``obs_keys`` and ``action_keys`` may name several agents' entries: a centralised MADDPG
    critic reads every agent's observation and action.
    """
    return TensorDictModule(
        ConcatMLP(obs_dim + action_dim + context_dim, 1, depth, width),
        in_keys=[*obs_keys, *action_keys, *context_keys],
        out_keys=[STATE_ACTION_VALUE],
    )

"""What a variant gives the policy learner: the context ``z`` beside the observation, and what
trains beside the policy. The learner kinds read it; the variants (``vom_torchrl.variants``) build it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.transforms import Transform

from vom_torchrl.objectives.recomputed_context import RecomputedContext, RelabelChain
from vom_torchrl.training.learner import Learner, OptimiserGroup


@dataclass(frozen=True)
class Context:
    """What a variant feeds to actor and critics besides the observation.

    ``module`` computes the context from the tensordict, under ``keys``, ``dim`` wide;
    ``env_transforms`` builds what the variant's envs must add (one fresh set per env), e.g. the
    opponent embedding computed as the episode unfolds.
    """

    module: TensorDictModule | None = None
    keys: tuple[NestedKey, ...] = ()
    dim: int = 0
    env_transforms: Callable[[], list[Transform]] = list
    actor_module: TensorDictModule | None = None  # the actor update's context, if not ``module``'s
    critic_module: TensorDictModule | None = None  # the critics' context, if not ``module``'s
    # trained beside the policy, given the policy's learner (one may sample its replay)
    auxiliaries: Callable[[Learner], list[Learner]] = lambda policy: []
    # recomputes the critics' context on sampled whole episodes before each policy update; the
    # policy learner then samples episodes instead of transitions (the thesis's psi and psi')
    relabel: RecomputedContext | RelabelChain | None = None
    # what the policy's replay keeps besides its loss's inputs: the data of an auxiliary sampling it
    replay_keys: tuple[NestedKey, ...] = ()
    # optimiser groups the policy learner steps besides actor and critics: a context network that
    # the policy's losses train through the relabelled context (an encoder trained end to end)
    policy_groups: Callable[[], list[OptimiserGroup]] = list
    # networks that only the policy's losses train (through the relabelled context), with no loss of
    # their own: held by the policy's loss, so that its checkpoint keeps them (the recurrent memories)
    policy_networks: tuple[nn.Module, ...] = ()
    # entries that the critics read and only the critic loss may train through: the actor loss
    # reads them detached, as TD3's actor loss trains the actor alone (the critics' own memory)
    critic_only_keys: tuple[NestedKey, ...] = ()

"""The learner's loss, chosen by one config key (``learner:``): a registry of policy learners.

An entry builds the networks a loss needs (conditioned on the variant's context), the loss, its
optimiser groups and its replay, and returns the policy that acts in the env with the
:class:`~vom_torchrl.training.learner.Learner` that trains it. The loop never sees which loss it
runs. Two ship:

* ``gumbel_td3`` (default): :class:`~vom_torchrl.objectives.GumbelTD3Loss`, the thesis's TD3 for
  one-hot actions, any number of action heads;
* ``discrete_sac``: TorchRL's own :class:`~torchrl.objectives.DiscreteSACLoss` over one
  categorical head, with its learned temperature.

Register another with :func:`register_learner`; ``learner: NAME`` then selects it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictModuleBase,
    TensorDictSequential,
)
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorDictReplayBuffer
from torchrl.modules import OneHotCategorical, ProbabilisticActor
from torchrl.objectives import DiscreteSACLoss, LossModule

from vom_torchrl.data.replay import make_episode_replay, make_transition_replay
from vom_torchrl.errors import VomError
from vom_torchrl.keys import ACTION, LEARNER, LOGITS, OBSERVATION, REWARD
from vom_torchrl.modules import GumbelTemperature, make_actor, make_critic
from vom_torchrl.modules.networks import ConcatMLP
from vom_torchrl.objectives import ForeachSoftUpdate, GumbelTD3Loss
from vom_torchrl.objectives.flags import broadcast_flag
from vom_torchrl.registry import Registry
from vom_torchrl.tasks import TaskSpec
from vom_torchrl.training.compile import loss_function
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.training.learner import Learner, OptimiserGroup

#: the policy learner's name in checkpoints; its metrics are logged as ``train/...``
POLICY = "policy"
ACTION_VALUE: NestedKey = (LEARNER, "action_value")

LearnerFactory = Callable[[TrainConfig, TaskSpec, Context], tuple[TensorDictModuleBase, Learner]]
LEARNERS: Registry[LearnerFactory] = Registry("learner")


def register_learner(name: str) -> Callable[[LearnerFactory], LearnerFactory]:
    """Add a policy learner under ``name``; a second registration of a name is refused."""
    return LEARNERS.register(name)


def get_learner(name: str) -> LearnerFactory:
    return LEARNERS.lookup(name)


def _params(params) -> list[nn.Parameter]:
    return list(params.values(True, True))


def actor_critic_groups(config: TrainConfig, loss: LossModule) -> list[OptimiserGroup]:
    """The critics' group and the actor's, which steps every ``actor_update_every`` updates (TD3's
    delay), for any loss with ``qvalue_network_params`` and ``actor_network_params``."""
    return [
        OptimiserGroup("critic", ("loss_qvalue",), _params(loss.qvalue_network_params), config.lr_critic,
                       config.grad_clip),
        OptimiserGroup("actor", ("loss_actor",), _params(loss.actor_network_params), config.lr_actor,
                       config.grad_clip, every=config.actor_update_every),
    ]


def transition_learner(config: TrainConfig, loss: LossModule, groups: list[OptimiserGroup],
                       context: Context | None = None, episode_length: int | None = None) -> Learner:
    """A policy learner on uniformly sampled transitions, ready once warm-up is over, computing its
    loss compiled when ``config.compile`` says so.

    With a context that relabels (``context.relabel``) it samples whole episodes of
    ``episode_length`` steps instead, ``batch_size // T`` of them, which the relabelling turns into
    transitions for the loss.
    """
    relabel = context.relabel if context is not None else None
    if relabel is None:
        replay = make_transition_replay(config.replay_capacity, config.batch_size, config.device)
        needed = config.batch_size
    else:
        if episode_length is None:
            raise VomError("a context that relabels sampled episodes needs the task's episode_length")
        length = episode_length
        replay = make_episode_replay(config.replay_capacity - config.replay_capacity % config.num_envs,
                                     config.num_envs, length, max(1, config.batch_size // length), config.device)
        needed = max(replay.num_envs, replay.num_sequences) * length  # a whole episode in every column

    def ready(frames: int) -> bool:
        return frames >= config.warmup_frames and len(replay) >= needed

    keys = {*loss.in_keys, ("next", "done"), ("next", "terminated"), *(relabel.in_keys if relabel else ())}
    if relabel is not None:  # recomputed at every update: storing them would only take memory
        keys -= set(relabel.out_keys)
    if context is not None:
        keys |= set(context.replay_keys)
        groups = [*groups, *context.policy_groups()]
        if context.policy_networks:  # in the loss's state dict, so in its checkpoint
            loss.add_module("context_networks", nn.ModuleList(context.policy_networks))
    return Learner(POLICY, loss, groups, replay, ready, target_updater=ForeachSoftUpdate(loss, tau=config.tau),
                   keys=sorted(keys, key=str), prepare=relabel, compute_loss=loss_function(loss, config.compile))


def td3_learner(config: TrainConfig, actor: TensorDictModuleBase, critic: TensorDictModuleBase,
                context: Context | None = None, episode_length: int | None = None, **keys: NestedKey) -> Learner:
    """``GumbelTD3Loss`` over ``actor`` and ``critic`` (``keys`` go to ``set_keys``), trained by
    :func:`actor_critic_groups` (``episode_length``: the task's, for a context that relabels)."""
    loss = GumbelTD3Loss(actor, critic, logit_regularization=config.logit_regularization,
                         normalize_rewards=config.normalize_rewards,
                         critic_only_inputs=context.critic_only_keys if context is not None else ())
    if keys:
        loss.set_keys(**keys)
    loss.make_value_estimator(gamma=config.gamma)
    return transition_learner(config, loss, actor_critic_groups(config, loss), context, episode_length)


def with_context(context: Context, actor: TensorDictSequential, critic: TensorDictModule
                 ) -> tuple[TensorDictSequential, TensorDictSequential, TensorDictModule]:
    """``(policy, actor, critic)`` with the variant's context computed in front of each: the
    policy acts on ``context.module``'s context, the actor update and the critics may read others."""
    if context.module is None:
        return actor, actor, critic
    return (TensorDictSequential(context.module, *actor.module),
            TensorDictSequential(context.actor_module or context.module, *actor.module),
            TensorDictSequential(context.critic_module or context.module, critic))


@register_learner("gumbel_td3")
def gumbel_td3(config: TrainConfig, spec: TaskSpec, context: Context) -> tuple[TensorDictModuleBase, Learner]:
    """TD3 with Gumbel-softmax actions (thesis 4.3): the default."""
    obs_dim, heads = spec.learner_obs_dim, spec.learner_action_heads
    temperature = GumbelTemperature(config.gumbel_temperature, config.gumbel_temperature_end,
                                    config.gumbel_anneal_frames)
    actor = make_actor(obs_dim, heads, context.keys, context.dim, config.depth, config.width, temperature)
    critic = make_critic(obs_dim, sum(heads), context.keys, context.dim, config.depth, config.width)
    policy, actor, critic = with_context(context, actor, critic)
    learner = td3_learner(config, actor, critic, context, spec.episode_length)
    learner.schedule = temperature.follow if config.gumbel_temperature_end is not None else None
    return policy, learner


def _as_float(action: torch.Tensor) -> torch.Tensor:
    return action.float()


class _AgentFlags:
    """Copies the env's ``done``/``terminated`` into the agent group, shaped like its reward:
    TorchRL's losses read every key from one group, while the env keeps these flags per env."""

    def __init__(self, group: str = LEARNER) -> None:
        self.group = group

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        reward = batch.get(("next", self.group, "reward"))
        for key in ("done", "terminated"):
            batch.set(("next", self.group, key), broadcast_flag(batch.get(("next", key)), reward))
        return batch


@register_learner("discrete_sac")
def discrete_sac(config: TrainConfig, spec: TaskSpec, context: Context) -> tuple[TensorDictModuleBase, Learner]:
    """TorchRL's ``DiscreteSACLoss``: a categorical policy, twin critics over every action, a
    learned temperature; each of actor, critics and temperature in an optimiser group of its own."""
    if len(spec.learner_action_heads) != 1:
        raise VomError(f"learner discrete_sac acts with one categorical head; {spec.name} has heads "
                       f"{spec.learner_action_heads}: use learner=gumbel_td3")
    n = spec.learner_action_heads[0]
    obs_dim = spec.learner_obs_dim

    def logits(ctx: TensorDictModule | None) -> ProbabilisticTensorDictSequential:
        net = TensorDictModule(body, in_keys=[OBSERVATION, *context.keys], out_keys=[LOGITS])
        modules = [ctx, net] if ctx is not None else [net]
        return ProbabilisticActor(TensorDictSequential(*modules), in_keys={"logits": LOGITS}, out_keys=[ACTION],
                                  distribution_class=OneHotCategorical, return_log_prob=False)

    body = ConcatMLP(obs_dim + context.dim, n, config.depth, config.width)
    actor = logits(context.actor_module or context.module)
    # the categorical samples integer one-hots; the env, and its random warm-up actions, use floats
    policy = TensorDictSequential(logits(context.module),
                                  TensorDictModule(_as_float, in_keys=[ACTION], out_keys=[ACTION]))
    critic: TensorDictModuleBase = TensorDictModule(
        ConcatMLP(obs_dim + context.dim, n, config.depth, config.width),
        in_keys=[OBSERVATION, *context.keys], out_keys=[ACTION_VALUE])
    if context.module is not None:
        critic = TensorDictSequential(context.critic_module or context.module, critic)
    loss = DiscreteSACLoss(actor, critic, action_space="one-hot", num_actions=n, loss_function="l2")
    loss.set_keys(action=ACTION, action_value=ACTION_VALUE, value=(LEARNER, "state_value"),
                  reward=REWARD, done=(LEARNER, "done"), terminated=(LEARNER, "terminated"))
    loss.make_value_estimator(gamma=config.gamma)
    alpha = OptimiserGroup("alpha", ("loss_alpha",), [loss.log_alpha], config.lr_actor, config.grad_clip)
    learner = transition_learner(config, loss, [*actor_critic_groups(config, loss), alpha], context,
                                 spec.episode_length)
    # transition_learner's replays are TensorDictReplayBuffers
    cast(TensorDictReplayBuffer, learner.replay).append_transform(_AgentFlags())
    return policy, learner


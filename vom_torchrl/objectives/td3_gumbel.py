"""TD3 for one-hot actions through Gumbel-softmax (thesis 4.3 and 5.2.1).

TorchRL's ``TD3Loss`` needs bounded continuous actions, and BenchMARL's DDPG/MADDPG refuse discrete
ones. This loss keeps TD3's twin critics with the min target (eq. 4.6-4.7) and its target actions
from the target actor *with exploration noise*, where the noise is the Gumbel sample itself
(:class:`vom_torchrl.modules.GumbelOneHot`). The actor maximises the first critic (eq. 4.8) with
the squared-logit regulariser of eq. 5.2, and rewards may be normalised per batch (eq. 5.1).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from dataclasses import dataclass
from typing import cast

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential, dispatch
from tensordict.utils import NestedKey, unravel_key
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators, dispatch_value_estimator, distance_loss
from torchrl.objectives.value import TD0Estimator

from vom_torchrl._compat import cache_values, clear_weakrefs, vmap_func
from vom_torchrl.errors import VomError
from vom_torchrl.keys import ACTION, LOGITS, REWARD
from vom_torchrl.objectives.flags import broadcast_flag

#: eq. 5.1: ``(r - mean) / (std + 1e-5)``
REWARD_NORM_EPS = 1e-5


class GumbelTD3Loss(LossModule):
    """TD3 with Gumbel-softmax actions, twin critics and the thesis's stabilisers.

    Args:
        actor_network: writes ``logits`` and a one-hot ``action`` (e.g.
            :func:`vom_torchrl.modules.make_actor`); run in ``RANDOM`` exploration inside the loss,
            so its action is a straight-through Gumbel sample.
        qvalue_network: ``Q(o, a, ...)`` writing ``state_action_value``; ``num_qvalue_nets``
            independently initialised copies are made from it.

    Keyword Args:
        num_qvalue_nets: critics (2: TD3's twins).
        logit_regularization: weight of ``mean(logits ** 2)`` in the actor loss (eq. 5.2; 1e-3).
        normalize_rewards: standardise rewards per batch before the target (eq. 5.1).
        loss_function: critic regression loss (``"l2"`` is eq. 4.7's squared error).
        delay_actor / delay_qvalue: keep target actor / critics, updated by ``SoftUpdate``.
        critic_only_inputs: entries of the batch that the critics read and only the critic loss
            may train through (a recurrent critic's memory, recomputed with gradient on sampled
            episodes): the actor loss reads them detached.

    The loss returns ``loss_actor`` (with the logit penalty in it, also reported alone as
    ``logit_penalty``, not a ``loss_*`` term, so that summing the terms counts it once) and
    ``loss_qvalue``; the actor loss puts no gradient on the critics and the critic loss none on
    the actor, so one backward of their sum followed by one optimiser step per network is a
    correct TD3 update. Delayed actor updates belong to the optimiser groups
    (:class:`vom_torchrl.training.learner.OptimiserGroup`).

    Examples:
        >>> from vom_torchrl.modules import make_actor, make_critic
        >>> actor, critic = make_actor(13, [5], depth=2, width=32), make_critic(13, 5, depth=2, width=32)
        >>> loss = GumbelTD3Loss(actor, critic).make_value_estimator(gamma=0.99)
        >>> data = TensorDict({
        ...     ("agent", "observation"): torch.randn(8, 1, 13),
        ...     ("agent", "action"): torch.eye(5)[torch.randint(5, (8, 1))],
        ...     ("next", "agent", "observation"): torch.randn(8, 1, 13),
        ...     ("next", "agent", "reward"): torch.randn(8, 1, 1),
        ...     ("next", "done"): torch.zeros(8, 1, dtype=torch.bool),
        ...     ("next", "terminated"): torch.zeros(8, 1, dtype=torch.bool),
        ... }, [8])
        >>> out = loss(data)
        >>> sorted(k for k in out.keys() if k.startswith("loss"))
        ['loss_actor', 'loss_qvalue']
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads and writes; rename any of them with ``set_keys``.

        Attributes:
            action: the one-hot action (concatenated heads).
            logits: the actor's logits, regularised in the actor loss.
            state_action_value: the critics' output.
            reward, done, terminated: read under ``"next"``; ``done``/``terminated`` may be
                per-env while the reward is per-agent: they are broadcast to the reward's shape.
            priority: where each sample's TD error (max over the critics) is written, in the input
                tensordict and the output, for prioritised replay.
        """

        action: NestedKey = ACTION
        logits: NestedKey = LOGITS
        state_action_value: NestedKey = ("agent", "state_action_value")
        reward: NestedKey = REWARD
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority: NestedKey = "td_error"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    out_keys = ["loss_actor", "loss_qvalue", "logit_penalty", "state_action_value_actor", "pred_value", "target_value"]

    actor_network: TensorDictModuleBase
    qvalue_network: TensorDictModuleBase
    actor_network_params: TensorDictParams
    qvalue_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModuleBase,
        qvalue_network: TensorDictModuleBase,
        *,
        num_qvalue_nets: int = 2,
        logit_regularization: float = 1e-3,
        normalize_rewards: bool = True,
        loss_function: str = "l2",
        delay_actor: bool = True,
        delay_qvalue: bool = True,
        critic_only_inputs: Iterable[NestedKey] = (),
    ) -> None:
        super().__init__()
        self.critic_only_inputs = [unravel_key(k) for k in critic_only_inputs]
        self._in_keys: list[NestedKey] | None = None
        self.delay_actor = delay_actor
        self.delay_qvalue = delay_qvalue
        self.convert_to_functional(actor_network, "actor_network", create_target_params=delay_actor)
        self.convert_to_functional(
            qvalue_network,
            "qvalue_network",
            num_qvalue_nets,
            create_target_params=delay_qvalue,
            compare_against=list(actor_network.parameters()),
        )
        self.num_qvalue_nets = num_qvalue_nets
        self.logit_regularization = logit_regularization
        self.normalize_rewards = normalize_rewards
        self.loss_function = loss_function
        self._vmap_qvalue = vmap_func(self.qvalue_network, randomness=self.vmap_randomness)
        self._stacked_critic = _stacked_critic(self.qvalue_network)

    # ------------------------------------------------------------------------------------ keys
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                value=self.tensor_keys.state_action_value,
                reward=self.tensor_keys.reward,
                done=self.tensor_keys.done,
                terminated=self.tensor_keys.terminated,
            )
        self._in_keys = None

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            keys = [
                self.tensor_keys.action,
                ("next", self.tensor_keys.reward),
                ("next", self.tensor_keys.done),
                ("next", self.tensor_keys.terminated),
                *self.actor_network.in_keys,
                *[("next", k) for k in self.actor_network.in_keys],
                *self.qvalue_network.in_keys,
                # the target critics read the next state's entries too (all but the action, which
                # the target actor writes): a context only the critics read lives there
                *[("next", k) for k in self.qvalue_network.in_keys
                  if unravel_key(k) != unravel_key(self.tensor_keys.action)],
            ]
            self._in_keys = sorted({unravel_key(k) for k in keys}, key=str)
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values: list[NestedKey]) -> None:
        self._in_keys = values

    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0, ValueEstimators.TD1, ValueEstimators.TDLambda)

    def make_value_estimator(self, value_type: ValueEstimators | type | object | None = None,
                             **hyperparams) -> GumbelTD3Loss:
        """As TorchRL's losses: a :class:`ValueEstimators` member, a ``ValueEstimatorBase``
        subclass or instance (given this loss's keys, which are nested under the agent group);
        returns ``self``. The next-state value is the min target critic the loss writes before
        estimating, so no value network is given to the estimator."""
        value_type, hyperparams = self._prepare_value_estimator_kwargs(value_type, **hyperparams)
        if value_type is None:  # an estimator class or instance, installed by LossModule: give it our keys
            self._forward_value_estimator_keys()
            return self
        dispatch_value_estimator(
            self,
            value_type,
            supported=self.SUPPORTED_VALUE_ESTIMATORS,
            tensor_keys={
                "value": self.tensor_keys.state_action_value,
                "reward": self.tensor_keys.reward,
                "done": self.tensor_keys.done,
                "terminated": self.tensor_keys.terminated,
            },
            value_network=None,
            **hyperparams,
        )
        return self

    # ---------------------------------------------------------------------------------- pieces
    @property
    @cache_values
    def _cached_detach_qvalue_network_params(self) -> TensorDictParams:
        return self.qvalue_network_params.detach()

    @property
    @cache_values
    def _cached_detach_first_qvalue_params(self) -> TensorDictBase:
        """The first critic's detached parameters, still stacked (``[1, ...]``)."""
        return self._cached_detach_qvalue_network_params[:1]

    def _critics(self, tensordict: TensorDictBase, params: TensorDictBase) -> torch.Tensor:
        """The values ``[K, *batch]`` of the K critics stacked in ``params`` (the per-agent value
        dim squeezed). A critic whose network can run stacked parameters itself (``ConcatMLP``'s
        ``forward_stacked``), alone or behind parameter-free context modules (every variant's
        critic), is called once with them; any other is vmapped over copies."""
        if self._stacked_critic is not None:
            front, key, network = self._stacked_critic
            td = tensordict
            if front:  # the context modules write their keys into a copy, not the caller's batch
                td = tensordict.select(*self.qvalue_network.in_keys, strict=False)
                for module in front:
                    td = module(td)
            inputs = [td.get(k) for k in network.in_keys]
            # _stacked_critic checked that the module has forward_stacked
            return getattr(network.module, "forward_stacked")(params.get(key), *inputs).squeeze(-1)
        td = tensordict.select(*self.qvalue_network.in_keys, strict=False)
        td = td.expand(params.batch_size[0], *td.batch_size)
        return self._vmap_qvalue(td, params).get(self.tensor_keys.state_action_value).squeeze(-1)

    def _act(self, tensordict: TensorDictBase, params: TensorDictParams) -> TensorDictBase:
        td = tensordict.select(*self.actor_network.in_keys, strict=False)
        with set_exploration_type(ExplorationType.RANDOM):
            module = self._actor_holding(params)
            if module is not None:
                return module(td)
            with params.to_module(self.actor_network):
                return self.actor_network(td)

    def _actor_holding(self, params: TensorDictParams) -> TensorDictModuleBase | None:
        """An actor module whose own tensors are ``params``: the actor itself for its parameters
        (``convert_to_functional`` leaves a single network holding them), a copy bound once to the
        target parameters for those; None for others, which are swapped in. Swapping parameters in
        and out cost more than the actor's maths at the thesis's sizes. A bound module is trusted
        only while it holds the very first tensor of ``params`` (a ``.to(device)`` replaces them)."""
        first = next(iter(params.values(True, True)))
        if params is self.actor_network_params:
            return self.actor_network if next(iter(self.actor_network.parameters())) is first else None
        if params is not self.target_actor_network_params:
            return None
        bound = self.__dict__.get("_bound_target_actor")  # kept out of the module tree and the state dict
        if bound is None or bound[0] is not first:
            module = copy.deepcopy(self.actor_network)
            params.to_module(module)
            bound = self.__dict__["_bound_target_actor"] = (first, module)
        return bound[1]

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``-Q1(o, mu(o)) + reg * mean(logits ** 2)`` (eq. 4.8 and 5.2)."""
        acted = self._act(tensordict, self.actor_network_params)
        context = tensordict.exclude(*acted.keys(True, True)).select(*self.qvalue_network.in_keys, strict=False)
        for key in self.critic_only_inputs:
            context.set(key, context.get(key).detach())
        # the first critic alone: the actor loss reads no other, and running the twins would double
        # its forward and backward for a value it throws away
        value = self._critics(acted.update(context), self._cached_detach_first_qvalue_params)[0]
        loss_q = -value.mean()
        penalty = self.logit_regularization * acted.get(self.tensor_keys.logits).pow(2).mean()
        return loss_q + penalty, {
            "state_action_value_actor": value.detach().mean(),
            "logit_penalty": penalty.detach(),
        }

    def value_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Twin critics regressed on ``r + gamma * min_i Q'_i(o', a' ~ mu'(o'))`` (eq. 4.6-4.7)."""
        reward = tensordict.get(("next", self.tensor_keys.reward))
        if self.normalize_rewards:
            reward = (reward - reward.mean()) / (reward.std() + REWARD_NORM_EPS)
        flags = {key: broadcast_flag(tensordict.get(("next", key)), reward)
                 for key in (self.tensor_keys.done, self.tensor_keys.terminated)}
        with torch.no_grad():
            next_td = step_mdp(tensordict, keep_other=True)
            target_actor = self.target_actor_network_params if self.delay_actor else self.actor_network_params
            next_td = next_td.update(self._act(next_td, target_actor))
            target_critics = self.target_qvalue_network_params if self.delay_qvalue else self.qvalue_network_params
            next_value = self._critics(next_td, target_critics).min(0).values.unsqueeze(-1)
            target = self._target(tensordict, reward, flags, next_value).squeeze(-1)
        current = self._critics(tensordict, self.qvalue_network_params)
        loss = distance_loss(current, target.expand_as(current), loss_function=self.loss_function)
        return loss.sum(0).mean(), {
            "td_error": (current - target).pow(2).detach(),
            "pred_value": current.detach(),
            "target_value": target.detach(),
        }

    def _target(self, tensordict: TensorDictBase, reward: torch.Tensor, flags: dict[NestedKey, torch.Tensor],
                next_value: torch.Tensor) -> torch.Tensor:
        """The value estimator's target from the (normalised) reward, the flags broadcast to it and
        the next state's value. TD(0), the default, is computed here from the tensors, as TorchRL's
        ``td0_return_estimate`` computes it; any other estimator reads them from a TensorDict."""
        estimator = self.value_estimator
        if (type(estimator) is TD0Estimator and not estimator.average_rewards
                and tensordict.get(estimator.tensor_keys.steps_to_next_obs, None) is None):
            terminated = flags[self.tensor_keys.terminated]
            return reward + estimator.gamma.to(reward.device) * (~terminated).int() * next_value
        td = tensordict.clone(False)
        td.set(("next", self.tensor_keys.reward), reward)
        for key, flag in flags.items():
            td.set(("next", key), flag)
        td.set(("next", self.tensor_keys.state_action_value), next_value)
        return estimator.value_estimate(td)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._value_estimator is None:
            raise VomError("call loss.make_value_estimator(gamma=...) before computing the loss")
        loss_actor, actor_info = self.actor_loss(tensordict)
        loss_qvalue, value_info = self.value_loss(tensordict)
        # the per-sample TD error (max over critics and agents), where a prioritised replay's
        # ``update_tensordict_priority`` reads it: in the sampled tensordict, as TorchRL's losses do
        td_error = value_info.pop("td_error").max(0).values.reshape(*tensordict.shape, -1).max(-1).values
        tensordict.set(self.tensor_keys.priority, td_error)
        out = TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_qvalue,
                self.tensor_keys.priority: td_error,
                **actor_info,
                **{k: v.mean() for k, v in value_info.items()},
            },
            batch_size=[],
        )
        clear_weakrefs(self, tensordict, "actor_network_params", "qvalue_network_params",
                       "target_actor_network_params", "target_qvalue_network_params")
        return out


def _stacked_critic(
    network: TensorDictModuleBase,
) -> tuple[list[TensorDictModuleBase], tuple[str, ...], TensorDictModule] | None:
    """How :meth:`GumbelTD3Loss._critics` may run ``network`` under stacked parameters without
    vmap: ``(front, key, last)``, where ``front`` are parameter-free modules to run first, ``last``
    wraps a module with ``forward_stacked`` and ``key`` is where its parameters sit in the loss's
    stacked critic parameters. None for any other critic, which is vmapped. The front modules run
    once for both critics, so they must be deterministic (the variants' context modules copy an
    entry): a front module that samples would give both critics one sample, where vmap gives each
    its own."""
    front: list[TensorDictModuleBase] = []
    key: tuple[str, ...] = ("module",)
    last = network
    if isinstance(network, TensorDictSequential):
        *front, last = cast(Iterable[TensorDictModuleBase], network.module)
        if any(True for module in front for _ in module.parameters()):
            return None
        key = ("module", str(len(front)), "module")
    if not isinstance(last, TensorDictModule) or not hasattr(last.module, "forward_stacked") or len(last.out_keys) != 1:
        return None
    return front, key, last

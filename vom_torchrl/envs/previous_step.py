"""The learner's previous action and reward as observations: the inference network's ``a_{t-1}, r_{t-1}``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from vom_torchrl.keys import ACTION, PREV_ACTION, PREV_REWARD, REWARD


class PreviousActionReward(Transform):
    """Writes the previous step's action and reward: zeros at an episode start, then the last step's.

    Keys are arguments, as in TorchRL's transforms (``InitTracker``, ``StepCounter``): ``action_key``
    and ``reward_key`` are read, ``prev_action_key`` and ``prev_reward_key`` written, each entry
    with one agent row (the learner's group of one).
    """

    def __init__(self, action_dim: int, action_key: NestedKey = ACTION, reward_key: NestedKey = REWARD,
                 prev_action_key: NestedKey = PREV_ACTION, prev_reward_key: NestedKey = PREV_REWARD) -> None:
        super().__init__(in_keys=[action_key, reward_key], out_keys=[prev_action_key, prev_reward_key])
        self.action_dim = action_dim

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        prev_action, prev_reward = self.out_keys
        device = tensordict_reset.device
        tensordict_reset.set(prev_action, torch.zeros(*batch, 1, self.action_dim, device=device))
        return tensordict_reset.set(prev_reward, torch.zeros(*batch, 1, 1, device=device))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        (action, reward), (prev_action, prev_reward) = self.in_keys, self.out_keys
        next_tensordict.set(prev_action, tensordict.get(action).to(torch.float32))
        return next_tensordict.set(prev_reward, next_tensordict.get(reward).clone())

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch, device = observation_spec.shape, observation_spec.device
        prev_action, prev_reward = self.out_keys
        observation_spec[prev_action] = Unbounded(shape=(*batch, 1, self.action_dim), device=device)
        observation_spec[prev_reward] = Unbounded(shape=(*batch, 1, 1), device=device)
        return observation_spec

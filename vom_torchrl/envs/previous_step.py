"""The learner's previous action and reward as observations: the inference network's ``a_{t-1}, r_{t-1}``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

ACTION = ("agent", "action")
REWARD = ("agent", "reward")
PREV_ACTION = ("agent", "prev_action")
PREV_REWARD = ("agent", "prev_reward")


class PreviousActionReward(Transform):
    """Writes ``("agent", "prev_action" | "prev_reward")``: zeros at an episode start, then the last step's."""

    def __init__(self, action_dim: int) -> None:
        super().__init__(in_keys=[ACTION, REWARD], out_keys=[PREV_ACTION, PREV_REWARD])
        self.action_dim = action_dim

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        tensordict_reset.set(PREV_ACTION, torch.zeros(*batch, 1, self.action_dim))
        return tensordict_reset.set(PREV_REWARD, torch.zeros(*batch, 1, 1))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(PREV_ACTION, tensordict.get(ACTION).to(torch.float32))
        return next_tensordict.set(PREV_REWARD, next_tensordict.get(REWARD).clone())

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch = observation_spec.shape
        observation_spec[PREV_ACTION] = Unbounded(shape=(*batch, 1, self.action_dim))
        observation_spec[PREV_REWARD] = Unbounded(shape=(*batch, 1, 1))
        return observation_spec

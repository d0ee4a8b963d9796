"""The Grover et al. 2018 baseline: a point embedding trained by imitation plus the triplet loss."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import set_recurrent_mode
from torchrl.objectives.common import LossModule

from vom_torchrl.errors import VomError
from vom_torchrl.keys import OPPONENT_ACTION, OPPONENT_OBSERVATION
from vom_torchrl.modules.opponent_model import heads_cross_entropy
from vom_torchrl.objectives.triplet import LAMBDA, inverse_squared_softmax


class GroverLoss(LossModule):
    """Imitation ``-log pi(a_t | o_t, e_t)`` on every episode plus ``lambda`` times eq. 4.4.

    Input ``[B, 3, T]`` as :class:`TripletLoss` (reference, positive, negative episodes); the
    imitation term uses all three, the triplet term compares their embeddings step by step.

    Args:
        encoder: a point encoder writing ``("embedding", "z")``
            (``make_opponent_encoder(task, point=True)``).
        policy_decoder: ``(z, o) -> action logits`` (:class:`ActionDecoder`).
        action_heads: the opponents' one-hot heads.
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = OPPONENT_OBSERVATION
        action: NestedKey = OPPONENT_ACTION
        embedding: NestedKey = ("embedding", "z")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_imitation", "loss_triplet", "triplet"]

    def __init__(self, encoder: TensorDictModuleBase, policy_decoder: nn.Module, action_heads: Sequence[int],
                 lam: float = LAMBDA) -> None:
        super().__init__()
        self.encoder = encoder
        self.policy_decoder = policy_decoder
        self.action_heads = list(action_heads)
        self.lam = lam

    @property
    def in_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.observation, self.tensor_keys.action, "is_init"]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.ndim != 3 or tensordict.shape[1] != 3:
            raise VomError(f"GroverLoss wants [B, 3, T] (reference, positive, negative) episodes, got {list(tensordict.shape)}")
        with set_recurrent_mode(True):
            flat = self.encoder(tensordict.flatten(0, 1).copy())
        z = flat.get(self.tensor_keys.embedding)
        obs = flat.get(self.tensor_keys.observation).flatten(-2)
        action = flat.get(self.tensor_keys.action).flatten(-2)
        logits = self.policy_decoder(z, obs)
        imitation = heads_cross_entropy(logits, action, self.action_heads)
        zz = z.unflatten(0, tensordict.shape[:2])
        d = inverse_squared_softmax(zz[:, 0], zz[:, 1], zz[:, 2]).mean()
        return TensorDict({"loss_imitation": imitation, "loss_triplet": self.lam * d, "triplet": d.detach()}, [])

"""The inverse squared softmax triplet loss (Grover et al. 2018; thesis eq. 4.4, algorithm 1)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from torchrl.objectives.common import LossModule

from vom_torchrl.errors import VomError
from vom_torchrl.modules.opponent_model import data_in_keys

#: thesis table 5.2
LAMBDA = 1.0


def inverse_squared_softmax(anchor: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor) -> torch.Tensor:
    """``d = 1 / (1 + exp(|z* - z-| - |z* - z+|))^2`` per step (eq. 4.4): small when z+ is the closer."""
    gap = (anchor - negative).norm(dim=-1) - (anchor - positive).norm(dim=-1)
    return torch.sigmoid(-gap).pow(2)


class TripletLoss(LossModule):
    """``lambda`` times eq. 4.4, averaged over steps, on (reference, positive, negative) episodes.

    The input is ``[B, 3, T]``: along dim 1 a reference episode and a positive episode of one
    opponent and a negative episode of another (algorithm 1), for every step ``t`` of which the
    encoder's embedding at ``t`` is compared (eq. 4.5 sums the per-step terms).
    """

    @dataclass
    class _AcceptedKeys:
        """``embedding`` is what is compared: the sample ``z`` (thesis) or the mean ``loc``."""

        embedding: NestedKey = ("embedding", "z")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_triplet", "triplet"]

    def __init__(self, encoder: TensorDictModuleBase, lam: float = LAMBDA) -> None:
        super().__init__()
        self.encoder = encoder
        self.lam = lam

    @property
    def in_keys(self) -> list[NestedKey]:
        return data_in_keys(self.encoder)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.ndim != 3 or tensordict.shape[1] != 3:
            raise VomError(f"TripletLoss wants [B, 3, T] (reference, positive, negative) episodes, got {list(tensordict.shape)}")
        with set_recurrent_mode(True), set_exploration_type(ExplorationType.RANDOM):
            flat = self.encoder(tensordict.flatten(0, 1).copy())
        z = flat.get(self.tensor_keys.embedding).unflatten(0, tensordict.shape[:2])
        d = inverse_squared_softmax(z[:, 0], z[:, 1], z[:, 2]).mean()
        return TensorDict({"loss_triplet": self.lam * d, "triplet": d.detach()}, batch_size=[])

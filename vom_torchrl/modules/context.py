"""Context modules: what a variant conditions the actor and critics on besides the observation."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from vom_torchrl.keys import CONTEXT, OPPONENT_ID


class _OneHotId(nn.Module):
    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n

    def forward(self, opponent_id: torch.Tensor) -> torch.Tensor:
        # [*B, 1] ids -> [*B, 1, n]: one row for the learner group of one
        return F.one_hot(opponent_id, self.n).to(torch.float32)


class OpponentIdOneHot(TensorDictModule):
    """The oracle's context: the one-hot id of the opponent playing this episode.

    An upper bound for any opponent model (it knows exactly who plays), used to validate the learner
    before opponent models exist.
    """

    def __init__(self, pool_size: int, out_key: NestedKey = CONTEXT) -> None:
        super().__init__(_OneHotId(pool_size), in_keys=[OPPONENT_ID], out_keys=[out_key])


class _ToLearnerGroup(nn.Module):
    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return z.unsqueeze(-2)  # [*B, z] -> [*B, 1, z]: the learner group of one


class EmbeddingContext(TensorDictModule):
    """The opponent embedding ``(embedding, z)`` as the learner group's context."""

    def __init__(self, in_key: NestedKey = ("embedding", "z"), out_key: NestedKey = CONTEXT) -> None:
        super().__init__(_ToLearnerGroup(), in_keys=[in_key], out_keys=[out_key])

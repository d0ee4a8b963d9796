"""Multi-head attention over the opponents' embeddings, queried by the learner's observation.

Iqbal and Sha 2019 (MAAC) let each agent attend to the other agents' encodings; here the learner's
observation is the query and each opponent's embedding ``z_i`` (``AgentwiseEncoder``) a key and a
value, so the context has one size whatever the number of opponents, and does not depend on their
order. It runs inside the actor and the critics, which train it with their own losses.
"""

from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from vom_torchrl.keys import CONTEXT, OBSERVATION


class AttentionPool(nn.Module):
    """``(observation [*B, 1, d], z [*B, n * z_dim]) -> [*B, 1, width]``: ``heads``-head scaled
    dot-product attention of the observation's query over the ``n`` embeddings, then an output layer.

    The maths of ``nn.MultiheadAttention`` written out in matrix products: TD3's twin critics run
    under ``vmap``, for which torch has no batching rule of its fused CPU attention kernel (it falls
    back to a loop, with a warning at every call).
    """

    def __init__(self, obs_dim: int, n_agents: int, z_dim: int, width: int, heads: int) -> None:
        super().__init__()
        self.n_agents, self.z_dim, self.heads = n_agents, z_dim, heads
        self.query = nn.Linear(obs_dim, width)
        self.key = nn.Linear(z_dim, width)
        self.value = nn.Linear(z_dim, width)
        self.out = nn.Linear(width, width)

    def forward(self, observation: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        batch = z.shape[:-1]
        agents = z.reshape(-1, self.n_agents, self.z_dim)
        query = self._split(self.query(observation.reshape(-1, 1, observation.shape[-1])))  # [N, heads, 1, d]
        key, value = self._split(self.key(agents)), self._split(self.value(agents))  # [N, heads, n, d]
        weights = torch.softmax(query @ key.transpose(-1, -2) / math.sqrt(query.shape[-1]), -1)
        pooled = (weights @ value).transpose(1, 2).flatten(-2)  # [N, 1, width]
        return self.out(pooled).reshape(*batch, 1, -1)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, L, width]`` -> ``[N, heads, L, width / heads]``."""
        return x.unflatten(-1, (self.heads, -1)).transpose(1, 2)


def attention_context(obs_dim: int, n_agents: int, z_dim: int, width: int, heads: int,
                      z_key: NestedKey = ("embedding", "z")) -> TensorDictModule:
    """An :class:`AttentionPool` writing the learner group's context from ``z_key``."""
    return TensorDictModule(AttentionPool(obs_dim, n_agents, z_dim, width, heads), in_keys=[OBSERVATION, z_key],
                            out_keys=[CONTEXT])

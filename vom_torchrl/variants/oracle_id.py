"""Oracle-id: the ceiling of what knowing the opponent can give on a pool."""

from __future__ import annotations

from vom_torchrl.modules.context import CONTEXT, OpponentIdOneHot
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.variants.base import Variant, register_variant


@register_variant
class OracleId(Variant):
    """The one-hot id of the playing opponent: an upper bound that no opponent model can pass."""

    name = "oracle_id"

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        return Context(OpponentIdOneHot(len(pool)), (CONTEXT,), len(pool))

"""What TOM and Grover share: the policy reads a pretrained embedding network's ``z`` of the
playing opponent's trajectory so far, computed in the env at every step."""

from __future__ import annotations

from tensordict.nn import TensorDictModuleBase

from vom_torchrl.errors import VomError
from vom_torchrl.modules.context import CONTEXT, EmbeddingContext
from vom_torchrl.modules.opponent_model import encoder_sizes
from vom_torchrl.opponent_models.store import load_opponent_model
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.variants.base import Variant


def load_model(pool: OpponentPool, config: TrainConfig, kind: str) -> TensorDictModuleBase:
    """``config.opponent_model``, checked against the pool and the kind the variant needs."""
    if config.opponent_model is None:
        raise VomError(f"variant {config.variant!r} needs a trained opponent model: set opponent_model=PATH")
    encoder, manifest = load_opponent_model(config.opponent_model, pool.task, pool.name)
    if manifest["pool_size"] != len(pool):
        raise VomError(f"opponent model {config.opponent_model} was trained against {manifest['pool_size']} opponents; "
                       f"pool {pool.name!r} has {len(pool)}")
    if manifest["kind"] != kind:
        raise VomError(f"variant {config.variant!r} needs a {kind!r} opponent model, "
                       f"{config.opponent_model} is {manifest['kind']!r}")
    return encoder


class EmbeddingVariant(Variant):
    """Actor and critics read the embedding network's ``z`` of the playing opponent's trajectory so
    far, computed in the env at every step."""

    relative_cost = 1.6

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        from vom_torchrl.envs.opponent_embedding import OpponentEmbedding

        assert self.model_kind is not None  # every embedding variant (tom, grover) names its model's kind
        encoder = load_model(pool, config, self.model_kind)
        return Context(EmbeddingContext(), (CONTEXT,), encoder_sizes(encoder)[0],
                       env_transforms=lambda: [OpponentEmbedding(encoder)])

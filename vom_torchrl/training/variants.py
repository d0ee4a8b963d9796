"""The variant registry: what each variant conditions the actor and critics on.

A variant is a wiring, not a new algorithm: every variant trains with :class:`GumbelTD3Loss`; it
only decides the context ``z`` that joins the observation. Register a new one with
:func:`register_variant` and select it in a recipe with ``variant: NAME``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from vom_torchrl.errors import VomError
from vom_torchrl.modules.context import CONTEXT, EmbeddingContext, OpponentIdOneHot
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.training.config import TrainConfig


@dataclass(frozen=True)
class Context:
    """What a variant feeds to actor and critics besides the observation.

    ``module`` computes the context from the tensordict, under ``keys``, ``dim`` wide;
    ``env_transforms`` builds what the variant's envs must add (one fresh set per env), e.g. the
    opponent embedding computed as the episode unfolds.
    """

    module: TensorDictModule | None = None
    keys: tuple[NestedKey, ...] = ()
    dim: int = 0
    env_transforms: Callable[[], list[Transform]] = list


ContextFactory = Callable[[OpponentPool, TrainConfig], Context]
VARIANTS: dict[str, ContextFactory] = {}


def register_variant(name: str) -> Callable[[ContextFactory], ContextFactory]:
    def add(factory: ContextFactory) -> ContextFactory:
        VARIANTS[name] = factory
        return factory

    return add


@register_variant("nom")
def no_model(pool: OpponentPool, config: TrainConfig) -> Context:
    """NOM: the learner's observation only."""
    return Context()


@register_variant("oracle_id")
def oracle_id(pool: OpponentPool, config: TrainConfig) -> Context:
    """The one-hot id of the playing opponent: an upper bound that no opponent model can pass."""
    return Context(OpponentIdOneHot(len(pool)), (CONTEXT,), len(pool))


def _embedding(pool: OpponentPool, config: TrainConfig, kind: str) -> Context:
    from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
    from vom_torchrl.training.opponent_model import load_opponent_model

    if config.opponent_model is None:
        raise VomError(f"variant {config.variant!r} needs a trained opponent model: set opponent_model=PATH")
    encoder, manifest = load_opponent_model(config.opponent_model, config.task, config.pool)
    if manifest["kind"] != kind:
        raise VomError(f"variant {config.variant!r} needs a {kind!r} opponent model, {config.opponent_model} is {manifest['kind']!r}")
    z_dim, width = manifest["z_dim"], manifest["width"]
    return Context(
        EmbeddingContext(), (CONTEXT,), z_dim,
        env_transforms=lambda: [OpponentEmbedding(encoder, z_dim, width)],
    )


@register_variant("tom")
def true_opponent_model(pool: OpponentPool, config: TrainConfig) -> Context:
    """TOM: the VAE embedding of the playing opponent's trajectory so far (thesis 5.3.2)."""
    return _embedding(pool, config, "vae")


@register_variant("grover")
def grover(pool: OpponentPool, config: TrainConfig) -> Context:
    """Grover et al. 2018: the point embedding trained by imitation and the triplet loss."""
    return _embedding(pool, config, "grover")


def get_variant(name: str, pool: OpponentPool, config: TrainConfig) -> Context:
    if name not in VARIANTS:
        raise VomError(f"unknown variant {name!r}; known variants: {', '.join(VARIANTS)}")
    return VARIANTS[name](pool, config)

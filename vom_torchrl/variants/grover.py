"""Grover et al. 2018's point embedding, the thesis's baseline opponent model."""

from __future__ import annotations

from vom_torchrl.variants.base import register_variant
from vom_torchrl.variants.embedding import EmbeddingVariant


@register_variant
class Grover(EmbeddingVariant):
    """Grover et al. 2018: the point embedding trained by imitation and the triplet loss."""

    name = "grover"
    model_kind = "grover"

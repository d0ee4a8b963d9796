"""TOM: the thesis's VAE embedding of the opponent (section 5.3.2)."""

from __future__ import annotations

from vom_torchrl.variants.base import register_variant
from vom_torchrl.variants.embedding import EmbeddingVariant


@register_variant
class TrueOpponentModel(EmbeddingVariant):
    """TOM: the VAE embedding of the playing opponent's trajectory so far (thesis 5.3.2)."""

    name = "tom"
    model_kind = "vae"

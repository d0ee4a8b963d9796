"""NOM, the thesis's baseline: no model of the opponent."""

from __future__ import annotations

from vom_torchrl.variants.base import Variant, register_variant


@register_variant
class NoModel(Variant):
    """NOM: the learner's observation only."""

    name = "nom"

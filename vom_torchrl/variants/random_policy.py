"""Random: the floor every return figure is read against."""

from __future__ import annotations

from vom_torchrl.variants.base import Variant, register_variant


@register_variant
class RandomPolicy(Variant):
    """Random: uniform actions, nothing trained; the floor of every return figure (figure 5.4)."""

    name = "random"
    relative_cost = 0.0
    learns = False

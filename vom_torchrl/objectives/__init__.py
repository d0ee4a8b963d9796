"""LossModules over TensorDicts."""

from __future__ import annotations

from vom_torchrl.objectives.td3_gumbel import GumbelTD3Loss

__all__ = ["GumbelTD3Loss"]

"""Opponent pools: fixed policies for one task, stored as safetensors + a JSON manifest."""

from __future__ import annotations

from vom_torchrl.opponents.pool import OpponentPool

__all__ = ["OpponentPool"]

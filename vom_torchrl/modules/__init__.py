"""Networks as ``TensorDictModule``s with declared keys."""

from __future__ import annotations

from vom_torchrl.modules.actor import GumbelOneHot, GumbelTemperature, make_actor
from vom_torchrl.modules.context import OpponentIdOneHot
from vom_torchrl.modules.critic import make_critic
from vom_torchrl.modules.networks import ConcatMLP

__all__ = ["ConcatMLP", "GumbelOneHot", "GumbelTemperature", "OpponentIdOneHot", "make_actor", "make_critic"]

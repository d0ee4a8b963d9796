"""Environments: the thesis scenarios on mpe2 and VMAS, and the learner's view of them."""

from __future__ import annotations

from vom_torchrl.envs.make_env import BACKENDS, make_env, opponent_sampling
from vom_torchrl.envs.opponent_sampling import OpponentSampling

__all__ = ["BACKENDS", "OpponentSampling", "make_env", "opponent_sampling"]

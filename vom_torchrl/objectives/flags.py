"""The env's done flags, shaped like an agent group's reward.

The env keeps ``done``/``terminated`` once per sub-environment (``[*B, 1]``) while a group's reward
carries an agent dimension (``[*B, agents, 1]``); a value target reads them side by side.
"""

from __future__ import annotations

import torch


def broadcast_flag(flag: torch.Tensor, reward: torch.Tensor) -> torch.Tensor:
    """``flag`` (``[*B, 1]``) repeated over every agent dimension ``reward`` has beyond it: a view,
    shaped like ``reward``."""
    while flag.ndim < reward.ndim:
        flag = flag.unsqueeze(-2)
    return flag.expand(reward.shape)

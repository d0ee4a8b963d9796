"""Learner policies shared by the opponent tests."""

from __future__ import annotations

import torch


def stand_still(td):
    """Every learner plays the no-op move."""
    action = torch.zeros(td.batch_size + (1, 5))
    action[..., 0] = 1
    return td.set(("agent", "action"), action)

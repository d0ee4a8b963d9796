"""Turning a wanted displacement into one of the five discrete MPE moves.

Scripted opponents decide *where* to go; this module decides *how*, the same way for all of them.
"""

from __future__ import annotations

import torch

from vom_torchrl.tasks import MOVE_ACTIONS

#: Under mpe2 physics (damping 0.25, dt 0.1) an agent that stops pushing still travels 0.4 * v,
#: so steering on ``target - 0.4 * v`` brakes in time instead of overshooting.
STOPPING_DISTANCE_PER_SPEED = 0.4
#: Inside this radius of the predicted stopping point the agent does nothing.
DEADBAND = 0.05


def move_towards(rel_target: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
    """One-hot move ``[..., 5]`` that pushes along the larger axis of the predicted error."""
    err = rel_target - STOPPING_DISTANCE_PER_SPEED * vel
    use_x = err[..., 0].abs() >= err[..., 1].abs()
    # mpe2 move order: 0 no-op, 1 -x, 2 +x, 3 -y, 4 +y
    x_move = torch.where(err[..., 0] < 0, 1, 2)
    y_move = torch.where(err[..., 1] < 0, 3, 4)
    move = torch.where(use_x, x_move, y_move)
    move = torch.where(err.norm(dim=-1) < DEADBAND, 0, move)
    return torch.nn.functional.one_hot(move, MOVE_ACTIONS).to(rel_target.dtype)

"""Scripted reference listeners for speaker-listener: the floor and the ceiling of a learner.

* the **centroid listener** heads for the centroid of the three landmarks, the best an agent that
  cannot read the speaker's code can do against a pool of speakers;
* the **decoding listener** reads the message with the playing speaker's true code (it is told
  the opponent id) and heads for the goal, what a perfect opponent model would allow.

A learner's progress is the share of the gap between the two that it closes.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from vom_torchrl.opponents.control import move_towards
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.scripted import N_COLOURS, _decoders

# listener observation: vel 0:2, landmarks (relative) 2:8, the speaker's symbol 8:13


class _Centroid(nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        landmarks = obs[..., 2:8].unflatten(-1, (N_COLOURS, 2))
        return move_towards(landmarks.mean(-2), obs[..., 0:2])


class _Decoding(nn.Module):
    def __init__(self, pool: OpponentPool) -> None:
        super().__init__()
        self.register_buffer("decode", _decoders(pool.params["code"]))

    def forward(self, obs: torch.Tensor, opponent_id: torch.Tensor) -> torch.Tensor:
        landmarks = obs[..., 2:8].unflatten(-1, (N_COLOURS, 2))
        heard = obs[..., 8:13]
        goal = self.decode[opponent_id].gather(-1, heard.argmax(-1, keepdim=True)).squeeze(-1)
        understood = (heard.sum(-1) > 0.5) & (goal >= 0)
        rel = landmarks.gather(-2, goal.clamp(min=0)[..., None, None].expand(*goal.shape, 1, 2)).squeeze(-2)
        rel = torch.where(understood[..., None], rel, landmarks.mean(-2))
        return move_towards(rel, obs[..., 0:2])


def centroid_listener() -> TensorDictModule:
    return TensorDictModule(_Centroid(), in_keys=[("agent", "observation")], out_keys=[("agent", "action")])


def decoding_listener(pool: OpponentPool) -> TensorDictModule:
    """Needs a speaker pool whose members are codes (the shipped scripted speaker-listener pool)."""
    if pool.kind != "speaker_code":
        raise ValueError(f"the decoding listener reads speaker codes; pool {pool.name!r} is of kind {pool.kind!r}")
    return TensorDictModule(
        _Decoding(pool), in_keys=[("agent", "observation"), "opponent_id"], out_keys=[("agent", "action")]
    )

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

from vom_torchrl.keys import ACTION, OBSERVATION, OPPONENT_ID
from vom_torchrl.opponents.control import move_towards
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.scripted import N_COLOURS, cyclic_codes, decoders, partner_code

# listener observation: vel 0:2, landmarks (relative) 2:8, the speaker's symbol 8:13


class _Centroid(nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        landmarks = obs[..., 2:8].unflatten(-1, (N_COLOURS, 2))
        return move_towards(landmarks.mean(-2), obs[..., 0:2])


class _Decoding(nn.Module):
    decode: torch.Tensor  # a buffer

    def __init__(self, pool: OpponentPool) -> None:
        super().__init__()
        self.register_buffer("decode", decoders(pool.params["code"]))

    def forward(self, obs: torch.Tensor, opponent_id: torch.Tensor) -> torch.Tensor:
        landmarks = obs[..., 2:8].unflatten(-1, (N_COLOURS, 2))
        heard = obs[..., 8:13]
        goal = self.decode[opponent_id].gather(-1, heard.argmax(-1, keepdim=True)).squeeze(-1)
        understood = (heard.sum(-1) > 0.5) & (goal >= 0)
        rel = landmarks.gather(-2, goal.clamp(min=0)[..., None, None].expand(*goal.shape, 1, 2)).squeeze(-2)
        rel = torch.where(understood[..., None], rel, landmarks.mean(-2))
        return move_towards(rel, obs[..., 0:2])


def centroid_listener() -> TensorDictModule:
    return TensorDictModule(_Centroid(), in_keys=[OBSERVATION], out_keys=[ACTION])


def decoding_listener(pool: OpponentPool) -> TensorDictModule:
    """Needs a speaker pool whose members are codes (the shipped scripted speaker-listener pool)."""
    if pool.kind != "speaker_code":
        raise ValueError(f"the decoding listener reads speaker codes; pool {pool.name!r} is of kind {pool.kind!r}")
    return TensorDictModule(
        _Decoding(pool), in_keys=[OBSERVATION, OPPONENT_ID], out_keys=[ACTION]
    )


# ------------------------------------------------------------- reference partners for pool acceptance
class _FleeingPrey(nn.Module):
    """Away from the predators (inverse-square), pulled back from the walls that cost reward."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        vel, pos = obs[..., 0:2], obs[..., 2:4]
        predators = obs[..., 8:14].unflatten(-1, (3, 2))
        away = -(predators / predators.pow(2).sum(-1, keepdim=True).clamp(min=1e-3)).sum(-2)
        away = away / away.norm(dim=-1, keepdim=True).clamp(min=1e-6)
        home = -pos * (pos.norm(dim=-1, keepdim=True) - 0.6).clamp(min=0) * 4
        return move_towards(0.5 * away + home, vel)


class _UncoveredLandmark(nn.Module):
    """Heads for the landmark farthest from both teammates: the one the team leaves open."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        landmarks = obs[..., 4:10].unflatten(-1, (3, 2))
        mates = obs[..., 10:14].unflatten(-1, (2, 2))
        cover = (landmarks[..., :, None, :] - mates[..., None, :, :]).norm(dim=-1).min(-1).values
        pick = cover.argmax(-1)
        goal = landmarks.gather(-2, pick[..., None, None].expand(*pick.shape, 1, 2)).squeeze(-2)
        return move_towards(goal, obs[..., 0:2])


class _CodePartner(nn.Module):
    """Double speaker-listener agent_0 that knows the partner's code (told the opponent id)."""

    codes: torch.Tensor  # buffers
    decode: torch.Tensor

    def __init__(self, codes: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("codes", codes)
        self.register_buffer("decode", decoders(codes))

    def forward(self, obs: torch.Tensor, opponent_id: torch.Tensor) -> torch.Tensor:
        code = self.codes[opponent_id]  # [*B, 1, 3]: the learner group has one agent
        return partner_code(obs, {"code": code.squeeze(-2), "decode": self.decode[opponent_id].squeeze(-2)})


def fleeing_prey() -> TensorDictModule:
    """A predator-prey learner that runs from the predators: the prey pools are judged against."""
    return TensorDictModule(_FleeingPrey(), in_keys=[OBSERVATION], out_keys=[ACTION])


def uncovered_landmark_agent() -> TensorDictModule:
    """A spread learner that takes the landmark its teammates leave open."""
    return TensorDictModule(_UncoveredLandmark(), in_keys=[OBSERVATION], out_keys=[ACTION])


def code_partner(codes: torch.Tensor) -> TensorDictModule:
    """A double speaker-listener learner that speaks and reads each member's code ``codes[id]``."""
    return TensorDictModule(
        _CodePartner(codes), in_keys=[OBSERVATION, OPPONENT_ID], out_keys=[ACTION]
    )


def reference_learner(pool: OpponentPool) -> TensorDictModule:
    """The task's fixed, near-optimal learner: pools are judged against it and opponent datasets
    are played against it (the thesis collected opponent trajectories against near-optimal agents).

    Speaker-listener: the decoding listener where the speakers are codes, else the centroid listener;
    double speaker-listener: the partner that speaks and reads each member's code; predator-prey:
    the fleeing prey; spread: the agent that takes the landmark its teammates leave open.
    """
    name = pool.task.name
    if name == "speaker_listener":
        return decoding_listener(pool) if pool.kind == "speaker_code" else centroid_listener()
    if name == "predator_prey":
        return fleeing_prey()
    if name == "spread":
        return uncovered_landmark_agent()
    codes = pool.params.get("code", cyclic_codes()[: len(pool)])  # a random team speaks no code
    return code_partner(codes)


#: what each reference learner is called in dataset manifests and reports
NAMES = {_Centroid: "centroid listener", _Decoding: "decoding listener", _FleeingPrey: "fleeing prey",
         _UncoveredLandmark: "uncovered-landmark agent", _CodePartner: "code partner"}


def reference_name(learner: TensorDictModule) -> str:
    return NAMES[type(learner.module)]

"""Learned opponent kinds: per-agent MLP teams (MADDPG pools), acting greedily.

Parameters are ``w{i}`` ``[M, n_opp, in, out]`` and ``b{i}`` ``[M, n_opp, out]`` for each layer
``i``; a double speaker-listener partner also stores its message ``code`` ``[M, 3]``, because its
movement is learned but its words are fixed (one code per member, as in the scripted pool).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vom_torchrl.opponents.scripted import N_COLOURS, Params, speak_code
from vom_torchrl.tasks import MOVE_ACTIONS


def agentwise_forward(x: torch.Tensor, weights: list[torch.Tensor], biases: list[torch.Tensor]) -> torch.Tensor:
    """``x [*B, n, in]`` through layers ``w [*W, n, in, out]``, ``b [*W, n, out]`` (ReLU between).

    ``*W`` is empty for one team, or the batch shape when every sub-environment has its own team.
    """
    for i, (w, b) in enumerate(zip(weights, biases)):
        x = torch.einsum("...ni,...nio->...no", x, w) + b
        if i < len(weights) - 1:
            x = torch.relu(x)
    return x


def _layers(params: Params) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    depth = sum(1 for k in params if k.startswith("w"))
    return [params[f"w{i}"] for i in range(depth)], [params[f"b{i}"] for i in range(depth)]


def team_mlp(obs: torch.Tensor, params: Params) -> torch.Tensor:
    """Greedy one-hot moves from each opponent's own MLP."""
    logits = agentwise_forward(obs, *_layers(params))
    return F.one_hot(logits.argmax(-1), MOVE_ACTIONS).to(obs.dtype)


def team_mlp_code(obs: torch.Tensor, params: Params) -> torch.Tensor:
    """A learned mover that speaks a fixed code (double speaker-listener: colour at obs 8:11)."""
    move = team_mlp(obs, {k: v for k, v in params.items() if k != "code"})
    return torch.cat([move, speak_code(obs[..., 8 : 8 + N_COLOURS], params["code"])], -1)


def uniform_random(obs: torch.Tensor, params: Params) -> torch.Tensor:
    """A baseline, never shipped: every head uniformly at random (``params['heads']`` per member)."""
    heads = params["heads"].reshape(-1, params["heads"].shape[-1])[0].tolist()
    parts = [F.one_hot(torch.randint(h, obs.shape[:-1], device=obs.device), h) for h in heads]
    return torch.cat(parts, -1).to(obs.dtype)


LEARNED_KINDS = {"team_mlp": team_mlp, "team_mlp_code": team_mlp_code, "uniform_random": uniform_random}

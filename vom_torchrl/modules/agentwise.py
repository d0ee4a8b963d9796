"""Per-agent MLPs evaluated in one batched call, and the centralised critic of MADDPG.

An :class:`AgentwiseMLP` keeps one weight tensor per layer with a leading agent dimension, so a
team's policy is a handful of plain tensors: exactly what an opponent pool stores (with a further
member dimension) and gathers per sub-environment.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from vom_torchrl.modules.networks import THESIS_DEPTH, THESIS_WIDTH
from vom_torchrl.opponents.learned import agentwise_forward


class AgentwiseMLP(nn.Module):
    """``n_agents`` independent MLPs (no parameter sharing), applied to ``[*B, n_agents, in]``."""

    def __init__(self, n_agents: int, in_features: int, out_features: int,
                 depth: int = THESIS_DEPTH, width: int = THESIS_WIDTH) -> None:
        super().__init__()
        sizes = [in_features] + [width] * (depth - 1) + [out_features]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:]):
            bound = 1 / math.sqrt(a)  # nn.Linear's default initialisation, per agent
            self.weights.append(nn.Parameter(torch.empty(n_agents, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n_agents, b).uniform_(-bound, bound)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return agentwise_forward(x, list(self.weights), list(self.biases))


class CentralCritic(nn.Module):
    """MADDPG's centralised critic: one team value from every agent's observation and action.

    The value is repeated for every agent, so that it lines up with per-agent team rewards.
    """

    def __init__(self, n_agents: int, obs_dim: int, action_dim: int,
                 depth: int = THESIS_DEPTH, width: int = THESIS_WIDTH) -> None:
        super().__init__()
        sizes = [n_agents * (obs_dim + action_dim)] + [width] * (depth - 1)
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        layers.append(nn.Linear(sizes[-1], 1))
        self.net = nn.Sequential(*layers)
        self.n_agents = n_agents

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        joint = torch.cat([obs.flatten(-2), action.flatten(-2)], dim=-1)
        value = self.net(joint)
        return value.unsqueeze(-2).expand(*value.shape[:-1], self.n_agents, 1)

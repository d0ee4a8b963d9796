"""One recurrent VAE encoder shared by every opponent agent: an embedding per opponent.

The thesis's embedding network reads the opponents' observations and actions concatenated, so a
team of three predators is one trajectory and one ``z``. Here each opponent agent's own
``(o_i, a_i)`` runs through the same layers (input layer, LSTM, Gaussian head: the thesis's
sizes), with the agents folded into the batch, and gives its own ``z_i``. The agents' embeddings
are written side by side, ``[*B, n * z_dim]``, and the LSTM state likewise, so the env transform,
the replay, the IICR and table 5.4 read them as they read the thesis's embedding; what pools them
(``tom_attention``'s multi-head attention) unflattens them again.

The decoders of :class:`Agentwise` reconstruct agent i's observation and action from ``z_i``
alone, so each embedding has to describe its own agent.
"""

from __future__ import annotations

from typing import Any, cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import recurrent_mode

from vom_torchrl.modules.networks import ConcatMLP
from vom_torchrl.modules.opponent_model import (
    EMBEDDING_DIM,
    EMBEDDING_WIDTH,
    OPP_ACTION,
    OPP_OBS,
    GaussianSample,
    SelfRunningEncoder,
    embedding_keys,
)
from vom_torchrl.tasks import TaskSpec


class AgentwiseEncoder(SelfRunningEncoder):
    """``(o_i, a_i)`` of each of ``n_agents`` opponents -> ``z_i``, one set of weights for all.

    In TorchRL's recurrent mode (``set_recurrent_mode(True)``) it reads ``[B, T]`` sequences, its
    state reset wherever ``is_init`` is set; otherwise one step, its state read from and written to
    ``(prefix, h | c)`` as TorchRL's ``LSTMModule`` does.
    """

    def __init__(self, n_agents: int, obs_dim: int, action_dim: int, z_dim: int = EMBEDDING_DIM,
                 width: int = EMBEDDING_WIDTH, prefix: str = "embedding") -> None:
        super().__init__()
        self.n_agents, self.z_dim, self.width = n_agents, z_dim, width
        self.features = nn.Sequential(nn.Linear(obs_dim + action_dim, width), nn.ReLU())
        self.lstm = nn.LSTM(width, width, batch_first=True)
        self.head = nn.Sequential(nn.Linear(width, 2 * z_dim), NormalParamExtractor())
        self.sample = GaussianSample()
        keys = embedding_keys(prefix)
        self.state_keys: list[tuple[str, str]] = [(prefix, name) for name in ("h", "c")]
        self.output_keys: list[NestedKey] = [keys["loc"], keys["scale"], keys["z"]]
        self.in_keys = cast(Any, [OPP_OBS, OPP_ACTION, "is_init", *self.state_keys])
        self.out_keys = cast(Any, [*self.output_keys, *(("next", *k) for k in self.state_keys)])

    def sizes(self) -> tuple[int, int]:
        return self.n_agents * self.z_dim, self.n_agents * self.width

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if recurrent_mode():
            return tensordict.update(self.episodes(tensordict))
        h, c = (tensordict.get(k, None) for k in self.state_keys)
        if h is None or c is None:
            h = c = self._zero_state(tensordict.batch_size)
        outputs, h, c = self.step(tensordict, h, c)
        tensordict.update(outputs)
        tensordict.set(("next", *self.state_keys[0]), h)
        tensordict.set(("next", *self.state_keys[1]), c)
        return tensordict

    def episodes(self, tensordict: TensorDictBase) -> TensorDictBase:
        x = self._features(tensordict)  # [B, T, n, width]
        batch, steps = x.shape[:2]
        is_init = tensordict.get("is_init").reshape(batch, steps)
        agents_first = x.transpose(1, 2).reshape(-1, steps, self.width)  # [B * n, T, width]
        if bool(is_init[:, 0].all()) and not bool(is_init[:, 1:].any()):  # whole episodes: one call
            hidden, _ = self.lstm(agents_first)
        else:  # the stored state at t = 0, reset wherever an episode starts
            h, c = (tensordict.get(k, None) for k in self.state_keys)
            if h is None or c is None:
                h = c = self._zero_state(torch.Size([batch]))
            else:
                h, c = h[:, 0], c[:, 0]
            outs = []
            for t in range(steps):
                reset = is_init[:, t].reshape(batch, 1, 1)
                h, c = (torch.where(reset, torch.zeros_like(s), s) for s in (h, c))
                out, (h, c) = self.lstm(agents_first[:, t:t + 1], self._agent_state(h, c))
                h, c = (s.reshape(batch, 1, -1) for s in (h, c))
                outs.append(out)
            hidden = torch.cat(outs, 1)
        hidden = hidden.reshape(batch, self.n_agents, steps, self.width).transpose(1, 2)
        return TensorDict(self._outputs(hidden), batch_size=tensordict.batch_size)

    def step(self, tensordict: TensorDictBase, h: torch.Tensor,
             c: torch.Tensor) -> tuple[dict[NestedKey, torch.Tensor], torch.Tensor, torch.Tensor]:
        reset = tensordict.get("is_init").reshape(*h.shape[:-2], 1, 1)
        h, c = (torch.where(reset, torch.zeros_like(state), state) for state in (h, c))
        x = self._features(tensordict)  # [*B, n, width]
        batch = x.shape[:-2]
        hidden, (h_next, c_next) = self.lstm(x.reshape(-1, 1, self.width), self._agent_state(h, c))
        outputs = self._outputs(hidden.reshape(*batch, self.n_agents, self.width))
        return outputs, h_next.reshape(*batch, 1, -1), c_next.reshape(*batch, 1, -1)

    def _features(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self.features(torch.cat([tensordict.get(OPP_OBS), tensordict.get(OPP_ACTION)], -1))

    def _agent_state(self, h: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[*B, 1, n * width]`` -> ``[1, B * n, width]``, agent i of row b at ``b * n + i``."""
        return h.reshape(1, -1, self.width), c.reshape(1, -1, self.width)

    def _zero_state(self, batch: torch.Size) -> torch.Tensor:
        return torch.zeros(*batch, 1, self.n_agents * self.width, device=next(self.lstm.parameters()).device)

    def _outputs(self, hidden: torch.Tensor) -> dict[NestedKey, torch.Tensor]:
        loc, scale = self.head(hidden)
        return dict(zip(self.output_keys, (v.flatten(-2) for v in (loc, scale, self.sample(loc, scale)))))


class Agentwise(nn.Module):
    """``net`` on each agent's slice of inputs that hold ``n_agents`` agents side by side
    (``[*B, n * d]``), its outputs side by side again: a decoder of one agent from its own ``z_i``."""

    def __init__(self, net: nn.Module, n_agents: int) -> None:
        super().__init__()
        self.net, self.n_agents = net, n_agents

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(*(x.unflatten(-1, (self.n_agents, -1)) for x in inputs)).flatten(-2)


def agentwise_decoders(task: TaskSpec, z_dim: int, width: int) -> tuple[Agentwise, Agentwise]:
    """``(observation decoder, action decoder)`` of eq. 4.3 for one agent from its ``z_i``:
    ``(z_i, o_{i,t-1}, a_{i,t-1}) -> o_{i,t}`` and ``(z_i, o_{i,t}) -> logits of a_{i,t}``."""
    obs, action, n = task.opponent_obs_dim, task.opponent_action_dim, task.n_opponents
    action_decoder = Agentwise(ConcatMLP(z_dim + obs, action, depth=2, width=width), n)
    obs_decoder = Agentwise(ConcatMLP(z_dim + obs + action, obs, depth=2, width=width), n)
    return obs_decoder, action_decoder


def make_agentwise_encoder(task: TaskSpec, z_dim: int = EMBEDDING_DIM,
                           width: int = EMBEDDING_WIDTH) -> AgentwiseEncoder:
    """The per-opponent embedding network of ``task``'s opponents."""
    return AgentwiseEncoder(task.n_opponents, task.opponent_obs_dim, task.opponent_action_dim, z_dim, width)

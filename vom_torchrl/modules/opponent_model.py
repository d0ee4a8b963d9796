"""The recurrent VAE opponent model (thesis 4.2): an LSTM encoder over the opponent's (o, a) giving a
Gaussian embedding per step, and the two decoders of eq. 4.3.

The encoder is a ``TensorDictSequential`` around TorchRL's ``LSTMModule``, so the same module runs
step by step in an env (its recurrent state travels in the tensordict and resets on ``is_init``)
and over whole ``[B, T]`` episodes under ``set_recurrent_mode(True)``.
"""

from __future__ import annotations

from typing import cast

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import LSTMModule, set_recurrent_mode

from vom_torchrl.errors import VomError
from vom_torchrl.keys import LOCAL_INPUTS, OPPONENT_ACTION, OPPONENT_OBSERVATION
from vom_torchrl.modules.networks import ConcatMLP
from vom_torchrl.tasks import TaskSpec

#: thesis 5.2.2: 2 layers of 100 units in the embedding network; 10-dimensional embeddings
EMBEDDING_WIDTH = 100
EMBEDDING_DIM = 10
OPP_OBS: NestedKey = OPPONENT_OBSERVATION
OPP_ACTION: NestedKey = OPPONENT_ACTION


def embedding_keys(prefix: str = "embedding") -> dict[str, NestedKey]:
    """The keys an encoder writes, under ``prefix`` (``embedding``; ``inference`` for the inference net)."""
    return {name: (prefix, name) for name in ("input", "features", "lstm", "loc", "scale", "z", "h", "c")}


def data_in_keys(module: TensorDictModuleBase) -> list[NestedKey]:
    """A recurrent module's inputs without its recurrent state: what a dataset must provide."""
    return [k for k in module.in_keys if not (isinstance(k, tuple) and k[-1] in ("h", "c"))]


class SelfRunningEncoder(TensorDictModuleBase):
    """A recurrent encoder that runs its own fast paths, where :func:`make_recurrent_encoder`'s
    layout of TensorDict modules does not hold (one LSTM shared by several agents).

    Its ``(prefix, z | loc | scale)`` and LSTM state ``(prefix, h | c)`` are flat ``[*B, d]`` and
    ``[*B, 1, width]`` entries, as a :func:`make_recurrent_encoder` encoder's are, so that the env
    transform, the replay and the metrics run it unchanged.
    """

    def sizes(self) -> tuple[int, int]:
        """``(z_dim, width)``: the embedding's and the recurrent state's flat sizes."""
        raise NotImplementedError

    def episodes(self, tensordict: TensorDictBase) -> TensorDictBase:
        """:func:`encode_episodes`: ``[B, T]`` sequences, from the state stored at ``t = 0`` or zero."""
        raise NotImplementedError

    def step(self, tensordict: TensorDictBase, h: torch.Tensor,
             c: torch.Tensor) -> tuple[dict[NestedKey, torch.Tensor], torch.Tensor, torch.Tensor]:
        """:func:`encode_step`: one step on ``[*B]`` inputs from the state ``(h, c)``."""
        raise NotImplementedError


def encoder_sizes(encoder: TensorDictModuleBase) -> tuple[int, int]:
    """``(z_dim, width)`` of a recurrent encoder: its embedding size and its LSTM's hidden size, read
    from the modules, so that what runs an encoder need not be told what the encoder knows."""
    if isinstance(encoder, SelfRunningEncoder):
        return encoder.sizes()
    lstms = [m for m in encoder.modules() if isinstance(m, LSTMModule)]
    linears = [m for m in encoder.modules() if isinstance(m, nn.Linear)]
    if len(lstms) != 1 or not linears:
        raise VomError("a recurrent encoder has one LSTMModule and a linear head (make_recurrent_encoder)")
    gaussian = any(isinstance(m, NormalParamExtractor) for m in encoder.modules())
    out = linears[-1].out_features
    return (out // 2 if gaussian else out), lstms[0].lstm.hidden_size


def heads_cross_entropy(logits: torch.Tensor, target: torch.Tensor, heads: list[int]) -> torch.Tensor:
    """Summed cross-entropy of one-hot ``target`` heads, repeated per agent along the last dim."""
    per_agent = heads * (target.shape[-1] // sum(heads))
    return cast(torch.Tensor, sum(  # of at least one head
        F.cross_entropy(lg.reshape(-1, n), tg.reshape(-1, n).argmax(-1))
        for lg, tg, n in zip(logits.split(per_agent, -1), target.split(per_agent, -1), per_agent)
    ))


class _Flatten(nn.Module):
    """Per-step input from group entries ``[*B, n_agents, d]``: agents flattened, entries joined."""

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.cat([x.flatten(-2) for x in inputs], -1)


class GaussianSample(nn.Module):
    """``loc + scale * eps`` (reparameterised) when exploring, ``loc`` otherwise."""

    def forward(self, loc: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        if exploration_type() in (ExplorationType.RANDOM, None):
            return loc + scale * torch.randn_like(loc)
        return loc


def make_recurrent_encoder(
    in_keys: list[NestedKey],
    in_features: int,
    z_dim: int = EMBEDDING_DIM,
    width: int = EMBEDDING_WIDTH,
    prefix: str = "embedding",
    point: bool = False,
    depth: int = 3,
) -> TensorDictSequential:
    """``in_keys`` per step -> Linear+ReLU -> LSTM -> (Linear+ReLU) x (depth - 3) -> (loc, scale) -> z,
    all under ``prefix``: ``depth`` counts the layers, the LSTM and the head included.

    With ``point`` the head writes ``z`` directly: the deterministic embedding of Grover et al. 2018.
    """
    if depth < 3:
        raise VomError(f"a recurrent encoder has at least 3 layers (input, LSTM, head), got depth {depth}")
    keys = embedding_keys(prefix)
    flatten = TensorDictModule(_Flatten(), in_keys=in_keys, out_keys=[keys["input"]])
    features = TensorDictModule(
        nn.Sequential(nn.Linear(in_features, width), nn.ReLU()), in_keys=[keys["input"]], out_keys=[keys["features"]]
    )
    lstm = LSTMModule(
        input_size=width, hidden_size=width,
        in_keys=[keys["features"], keys["h"], keys["c"]],
        out_keys=[keys["lstm"], ("next", *keys["h"]), ("next", *keys["c"])],
    )
    hidden = [m for _ in range(depth - 3) for m in (nn.Linear(width, width), nn.ReLU())]
    if point:
        head = TensorDictModule(nn.Sequential(*hidden, nn.Linear(width, z_dim)), in_keys=[keys["lstm"]],
                                out_keys=[keys["z"]])
        return TensorDictSequential(flatten, features, lstm, head)
    head = TensorDictModule(
        nn.Sequential(*hidden, nn.Linear(width, 2 * z_dim), NormalParamExtractor()),
        in_keys=[keys["lstm"]], out_keys=[keys["loc"], keys["scale"]],
    )
    sample = TensorDictModule(GaussianSample(), in_keys=[keys["loc"], keys["scale"]], out_keys=[keys["z"]])
    return TensorDictSequential(flatten, features, lstm, head, sample)


def make_local_encoder(task: TaskSpec, inputs: list[str], z_dim: int, width: int, prefix: str,
                       point: bool = False, depth: int = 3) -> TensorDictSequential:
    """:func:`make_recurrent_encoder` over the learner's own ``inputs`` (names of
    :data:`~vom_torchrl.keys.LOCAL_INPUTS`), their widths read from ``task``: the inference network,
    the local encoders and the recurrent policy's memories."""
    widths = {"observation": task.learner_obs_dim, "action": task.learner_action_dim, "reward": 1}
    return make_recurrent_encoder([LOCAL_INPUTS[n] for n in inputs], sum(widths[n] for n in inputs), z_dim, width,
                                  prefix=prefix, point=point, depth=depth)


def encode_episodes(encoder: TensorDictModuleBase, tensordict: TensorDictBase) -> TensorDictBase:
    """A :func:`make_recurrent_encoder` encoder over ``[B, T]`` sequences from a zero state.

    Where the sequences start at an episode start (``is_init`` at ``t = 0``) and hold no other,
    the layers run as plain torch calls on ``[B, T, ...]`` tensors: the numbers of the TensorDict
    modules in recurrent mode (a test holds them bit for bit equal), without the recurrent
    module's per-call bookkeeping, which cost as much as the LSTM's maths at the thesis's sizes
    (docs/performance.md, "The inference arm's cost"). Any other sequence runs the modules.
    Returns what the encoder writes under its prefix (``loc``, ``scale``, ``z``), ``[B, T, ...]``.
    """
    if isinstance(encoder, SelfRunningEncoder):
        return encoder.episodes(tensordict)
    is_init = tensordict.get("is_init")
    flatten, features, lstm, head, sample = _layers(encoder)
    if not bool(is_init[:, 0].all()) or bool(is_init[:, 1:].any()):
        states = [k for k in encoder.in_keys if k not in data_in_keys(encoder)]
        with set_recurrent_mode(True):
            out = encoder(tensordict.exclude(*states).copy())
        return out.select(*(k for k in encoder.out_keys if k[-1] in ("loc", "scale", "z")))
    x = features.module(flatten.module(*(tensordict.get(k) for k in flatten.in_keys)))
    hidden, _ = lstm.lstm(x)  # batch_first, zero initial state
    outputs = dict(zip(head.out_keys, _as_tuple(head.module(hidden))))
    for module in sample:
        outputs.update(zip(module.out_keys, _as_tuple(module.module(*(outputs[k] for k in module.in_keys)))))
    return TensorDict(outputs, batch_size=tensordict.batch_size)


def encode_step(encoder: TensorDictModuleBase, tensordict: TensorDictBase, h: torch.Tensor,
                c: torch.Tensor) -> tuple[dict[NestedKey, torch.Tensor], torch.Tensor, torch.Tensor]:
    """One step of a :func:`make_recurrent_encoder` encoder on ``[*B]`` inputs from the LSTM state
    ``(h, c)`` (``[*B, 1, width]``, zeroed where ``is_init``), as plain torch calls: the numbers of
    the modules in sequential mode (a test holds them equal), for an encoder that runs in the env at
    every step. Returns what it writes under its prefix (``loc``, ``scale``, ``z``) and the next state."""
    if isinstance(encoder, SelfRunningEncoder):
        return encoder.step(tensordict, h, c)
    flatten, features, lstm, head, sample = _layers(encoder)
    reset = tensordict.get("is_init").reshape(*h.shape[:-2], 1, 1)
    h, c = (torch.where(reset, torch.zeros_like(state), state) for state in (h, c))
    x = features.module(flatten.module(*(tensordict.get(k) for k in flatten.in_keys)))
    batch = x.shape[:-1]
    hidden, (h_next, c_next) = lstm.lstm(x.reshape(-1, 1, x.shape[-1]),
                                         (h.reshape(1, -1, h.shape[-1]), c.reshape(1, -1, c.shape[-1])))
    outputs = dict(zip(head.out_keys, _as_tuple(head.module(hidden.reshape(*batch, -1)))))
    for module in sample:
        outputs.update(zip(module.out_keys, _as_tuple(module.module(*(outputs[k] for k in module.in_keys)))))
    return outputs, h_next.reshape(*batch, 1, -1), c_next.reshape(*batch, 1, -1)


_Layers = tuple[TensorDictModule, TensorDictModule, LSTMModule, TensorDictModule, list[TensorDictModule]]


def _layers(encoder: TensorDictModuleBase) -> _Layers:
    """A :func:`make_recurrent_encoder` encoder's flatten, features, LSTM and head modules, and its
    sample module (a Gaussian encoder's; none for a point one)."""
    flatten, features, lstm, head, *sample = cast(TensorDictSequential, encoder).module
    return cast(_Layers, (flatten, features, lstm, head, sample))


def _as_tuple(value: torch.Tensor | tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
    return value if isinstance(value, tuple) else (value,)


def make_opponent_encoder(
    task: TaskSpec, z_dim: int = EMBEDDING_DIM, width: int = EMBEDDING_WIDTH, point: bool = False
) -> TensorDictSequential:
    """The embedding network ``p(z | o_opp, a_opp)`` over every opponent's observation and action
    (``point``: Grover et al.'s deterministic encoder)."""
    in_features = task.n_opponents * (task.opponent_obs_dim + task.opponent_action_dim)
    return make_recurrent_encoder([OPP_OBS, OPP_ACTION], in_features, z_dim, width, point=point)


class ObservationDecoder(nn.Module):
    """``(z_t, o_{t-1}, a_{t-1}) -> o_t`` over the opponents' concatenated observations (eq. 4.3)."""

    def __init__(self, task: TaskSpec, z_dim: int = EMBEDDING_DIM, width: int = EMBEDDING_WIDTH) -> None:
        super().__init__()
        obs, act = task.n_opponents * task.opponent_obs_dim, task.n_opponents * task.opponent_action_dim
        self.net = ConcatMLP(z_dim + obs + act, obs, depth=2, width=width)

    def forward(self, z: torch.Tensor, prev_obs: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        return self.net(z, prev_obs, prev_action)


class ActionDecoder(nn.Module):
    """``(z_t, o_t) -> logits of a_t`` over the opponents' concatenated action heads (eq. 4.3)."""

    def __init__(self, task: TaskSpec, z_dim: int = EMBEDDING_DIM, width: int = EMBEDDING_WIDTH) -> None:
        super().__init__()
        obs, act = task.n_opponents * task.opponent_obs_dim, task.n_opponents * task.opponent_action_dim
        self.net = ConcatMLP(z_dim + obs, act, depth=2, width=width)

    def forward(self, z: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return self.net(z, obs)

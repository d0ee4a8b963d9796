"""Run a frozen recurrent encoder inside the env, so the embedding is part of what the learner sees.

TOM and Grover condition actor and critics on the opponent's embedding at every step, at ``t`` and
at ``t + 1`` alike; computing it in the env puts ``("embedding", "z")`` both at the root and under
``"next"`` of every transition, so the replay and the loss need nothing special. The encoder's LSTM
state travels with the observations and starts from zero at every episode start (``is_init``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from vom_torchrl.modules.opponent_model import data_in_keys, encode_step, encoder_sizes


class OpponentEmbedding(Transform):
    """Write ``(prefix, z | loc | scale)`` and the LSTM state ``(prefix, h | c)`` at every step.

    ``z`` is sampled when exploring and the mean otherwise (TorchRL's exploration type), as the
    encoder's ``GaussianSample`` decides; a point encoder writes ``z`` only. The encoder runs without
    gradient but is not copied: an inference network still being trained acts with its current
    weights.
    """

    def __init__(self, encoder: TensorDictModuleBase, prefix: str = "embedding") -> None:
        self.prefix = prefix
        self.inputs = [k for k in data_in_keys(encoder) if k != "is_init"]
        self.outputs = [k for k in encoder.out_keys if k[0] == prefix and k[-1] in ("z", "loc", "scale")]
        super().__init__(in_keys=self.inputs, out_keys=[*self.outputs, (prefix, "h"), (prefix, "c")])
        self.encoder = encoder
        self.z_dim, self.width = encoder_sizes(encoder)  # the encoder says, not the caller

    def _embed(self, target: TensorDictBase, state: TensorDictBase | None) -> TensorDictBase:
        h, c = (state.get((self.prefix, name), None) if state is not None else None for name in ("h", "c"))
        if h is None or c is None:
            h = c = torch.zeros(*target.batch_size, 1, self.width, device=self._device())
        with torch.no_grad():
            outputs, h, c = encode_step(self.encoder, target, h, c)
        for key in self.outputs:
            target.set(key, outputs[key])
        target.set((self.prefix, "h"), h)
        target.set((self.prefix, "c"), c)
        return target

    def _device(self) -> torch.device:
        return next(self.encoder.parameters()).device

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # is_init is True where envs reset, which zeroes their state; TorchRL then keeps the
        # previous entries of the sub-envs that were not reset
        return self._embed(tensordict_reset, None)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._embed(next_tensordict, tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch, device = observation_spec.shape, observation_spec.device
        for key in self.outputs:
            observation_spec[key] = Unbounded(shape=(*batch, self.z_dim), device=device)
        for name in ("h", "c"):
            observation_spec[(self.prefix, name)] = Unbounded(shape=(*batch, 1, self.width), device=device)
        return observation_spec

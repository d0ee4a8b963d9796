"""The inference network's loss: ``KL(q(z | o, a, r) || p(z | o_opp, a_opp))`` per step (eq. 4.11)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torchrl.modules import set_recurrent_mode
from torchrl.objectives.common import LossModule

from vom_torchrl.errors import VomError
from vom_torchrl.modules.opponent_model import data_in_keys


def gaussian_kl(loc_q: torch.Tensor, scale_q: torch.Tensor, loc_p: torch.Tensor, scale_p: torch.Tensor) -> torch.Tensor:
    """``KL(N(loc_q, scale_q) || N(loc_p, scale_p))`` summed over the last dimension."""
    var_q, var_p = scale_q.pow(2), scale_p.pow(2)
    return (scale_p.log() - scale_q.log() + (var_q + (loc_q - loc_p).pow(2)) / (2 * var_p) - 0.5).sum(-1)


class InferenceKLLoss(LossModule):
    """Mode-seeking KL from the inference distribution to the (fixed) embedding distribution.

    Only the inference network learns (thesis 4.4: the embedding is held fixed). Given an
    ``embedding_network``, it runs over the same ``[B, T]`` episodes without gradient; without one,
    the embedding's ``loc`` and ``scale`` are read from the data, as the env's
    ``OpponentEmbedding`` wrote them at collection: the network is frozen, so they are the same
    numbers (a test checks it), at no cost per update and with no opponent data in the replay.

    Examples:
        >>> from vom_torchrl.modules.opponent_model import make_recurrent_encoder
        >>> inference = make_recurrent_encoder([("agent", "observation")], 13, z_dim=4, width=16, prefix="inference")
        >>> loss = InferenceKLLoss(inference)
        >>> sorted(map(str, loss.in_keys))[:2]
        ["('agent', 'observation')", "('embedding', 'loc')"]
    """

    @dataclass
    class _AcceptedKeys:
        inference_loc: NestedKey = ("inference", "loc")
        inference_scale: NestedKey = ("inference", "scale")
        embedding_loc: NestedKey = ("embedding", "loc")
        embedding_scale: NestedKey = ("embedding", "scale")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_inference", "kl"]

    def __init__(self, inference_network: TensorDictModuleBase,
                 embedding_network: TensorDictModuleBase | None = None) -> None:
        super().__init__()
        self.inference_network = inference_network
        self.embedding_network = embedding_network

    def _networks(self) -> list[TensorDictModuleBase]:
        return [n for n in (self.inference_network, self.embedding_network) if n is not None]

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = {k for net in self._networks() for k in data_in_keys(net)}
        if self.embedding_network is None:
            keys |= {self.tensor_keys.embedding_loc, self.tensor_keys.embedding_scale}
        return sorted(keys, key=str)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """KL over ``[B, T]`` whole episodes, the networks started from a zero state.

        The recurrent states stored beside the data are those the env computed at collection, with
        older weights, and a sequence-mode LSTM would start from the first step's; starting from
        zero at ``is_init`` instead makes training see exactly what execution computes step by step.
        """
        keys = self.tensor_keys
        starts = tensordict.get("is_init")[:, 0]
        if not bool(starts.all()):
            raise VomError("InferenceKLLoss wants [B, T] sequences that start at episode starts (is_init at t=0)")
        states = [k for net in self._networks() for k in net.in_keys if k not in data_in_keys(net)]
        tensordict = tensordict.exclude(*states)
        with set_recurrent_mode(True):
            target = tensordict
            if self.embedding_network is not None:
                with torch.no_grad():
                    target = self.embedding_network(tensordict.copy())
            q = self.inference_network(tensordict.copy())
        kl = gaussian_kl(q.get(keys.inference_loc), q.get(keys.inference_scale),
                         target.get(keys.embedding_loc), target.get(keys.embedding_scale)).mean()
        return TensorDict({"loss_inference": kl, "kl": kl.detach()}, batch_size=[])

"""The inference network's loss: ``KL(q(z | o, a, r) || p(z | o_opp, a_opp))`` per step (eq. 4.11)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule

from vom_torchrl.errors import VomError
from vom_torchrl.modules.opponent_model import data_in_keys, encode_episodes
from vom_torchrl.objectives.kl import gaussian_kl
from vom_torchrl.objectives.recomputed_context import RecomputedContext


class InferenceKLLoss(LossModule):
    """Mode-seeking KL from the inference distribution to the (fixed) embedding distribution.

    Only the inference network learns (thesis 4.4: the embedding is held fixed). Given an
    ``embedding_network``, it runs over the same ``[B, T]`` episodes without gradient; without one,
    the embedding's ``loc`` and ``scale`` are read from the data, as the env's
    ``OpponentEmbedding`` wrote them at collection: the network is frozen, so they are the same
    numbers (a test checks it), at no cost per update and with no opponent data in the replay.

    With ``delay_inference`` the loss keeps a target copy of the inference network (``psi'``,
    thesis algorithm 2), moved by a ``SoftUpdate`` like TD3's targets; :class:`InferenceContext`
    reads it for the critics' next-state context.

    Examples:
        >>> from torchrl.objectives import SoftUpdate
        >>> from vom_torchrl.modules.opponent_model import make_recurrent_encoder
        >>> inference = make_recurrent_encoder([("agent", "observation")], 13, z_dim=4, width=16, prefix="inference")
        >>> loss = InferenceKLLoss(inference, delay_inference=True)
        >>> sorted(map(str, loss.in_keys))[:2]
        ["('agent', 'observation')", "('embedding', 'loc')"]
        >>> SoftUpdate(loss, tau=0.01).step()  # psi' <- 0.01 psi + 0.99 psi'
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
    inference_network: TensorDictModuleBase
    inference_network_params: TensorDictParams
    target_inference_network_params: TensorDictParams

    def __init__(self, inference_network: TensorDictModuleBase,
                 embedding_network: TensorDictModuleBase | None = None, delay_inference: bool = False) -> None:
        super().__init__()
        # the module keeps its own parameters (the env's transform runs it as it trains); the
        # functional copy only adds psi' beside them
        self.convert_to_functional(inference_network, "inference_network", create_target_params=delay_inference)
        self.delay_inference = delay_inference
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
        target = tensordict
        if self.embedding_network is not None:
            with torch.no_grad():
                target = encode_episodes(self.embedding_network, tensordict)
        q = encode_episodes(self.inference_network, tensordict)
        kl = gaussian_kl(q.get(keys.inference_loc), q.get(keys.inference_scale),
                         target.get(keys.embedding_loc), target.get(keys.embedding_scale)).mean()
        return TensorDict({"loss_inference": kl, "kl": kl.detach()}, batch_size=[])


class InferenceContext(RecomputedContext):
    """The critics' context recomputed on sampled whole episodes, as the thesis's algorithm 2 does:
    ``z ~ q_psi`` at each step and ``z' ~ q_psi'`` (the target inference network) at the next.

    The env wrote a context at collection, with the weights of that time; an update long after
    reads the current network instead, and the target's next-state context moves slowly, as TD3's
    target critics do.
    """

    def __init__(self, loss: InferenceKLLoss, z_key: NestedKey = ("inference", "z")) -> None:
        super().__init__(loss.inference_network, loss.target_inference_network_params if loss.delay_inference else None,
                         z_key)

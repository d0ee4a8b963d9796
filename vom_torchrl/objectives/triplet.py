"""The inverse squared softmax triplet loss (Grover et al. 2018; thesis eq. 4.4, algorithm 1)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from torchrl.objectives.common import LossModule

from vom_torchrl.errors import VomError
from vom_torchrl.modules.opponent_model import data_in_keys

#: thesis table 5.2
LAMBDA = 1.0


def inverse_squared_softmax(anchor: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor) -> torch.Tensor:
    """``d = 1 / (1 + exp(|z* - z-| - |z* - z+|))^2`` per step (eq. 4.4): small when z+ is the closer."""
    gap = (anchor - negative).norm(dim=-1) - (anchor - positive).norm(dim=-1)
    return torch.sigmoid(-gap).pow(2)


def check_triplets(tensordict: TensorDictBase, loss: str) -> None:
    """Refuse anything but ``[B, 3, T]`` (reference, positive, negative) episodes, naming ``loss``."""
    if tensordict.ndim != 3 or tensordict.shape[1] != 3:
        raise VomError(f"{loss} wants [B, 3, T] (reference, positive, negative) episodes, got {list(tensordict.shape)}")


class TripletLoss(LossModule):
    """``lambda`` times eq. 4.4, averaged over steps, on (reference, positive, negative) episodes.

    The input is ``[B, 3, T]``: along dim 1 a reference episode and a positive episode of one
    opponent and a negative episode of another (algorithm 1), for every step ``t`` of which the
    encoder's embedding at ``t`` is compared (eq. 4.5 sums the per-step terms).

    :meth:`embed` and :meth:`terms` are the two halves of :meth:`forward`, so that a loss that adds
    a term on the same embeddings (:class:`GroverLoss`) runs the encoder once and reuses this one.

    Examples:
        >>> from vom_torchrl.modules.opponent_model import make_opponent_encoder
        >>> from vom_torchrl.tasks import get_task
        >>> task = get_task("speaker_listener")
        >>> n_obs, n_act = task.opponent_obs_dim, task.opponent_action_dim
        >>> triplets = TensorDict({
        ...     ("opponent", "observation"): torch.randn(2, 3, 5, 1, n_obs),
        ...     ("opponent", "action"): torch.eye(n_act)[torch.randint(n_act, (2, 3, 5, 1))],
        ...     "is_init": (torch.arange(5) == 0).expand(2, 3, 5).unsqueeze(-1),
        ... }, [2, 3, 5])
        >>> loss = TripletLoss(make_opponent_encoder(task, z_dim=4, width=16, point=True), lam=0.5)
        >>> out = loss(triplets)
        >>> 0 < out["triplet"].item() < 1, bool(out["loss_triplet"] == 0.5 * out["triplet"])
        (True, True)
    """

    @dataclass
    class _AcceptedKeys:
        """``embedding`` is what is compared: the sample ``z`` (thesis) or the mean ``loc``."""

        embedding: NestedKey = ("embedding", "z")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_triplet", "triplet"]

    def __init__(self, encoder: TensorDictModuleBase, lam: float = LAMBDA) -> None:
        super().__init__()
        self.encoder = encoder
        self.lam = lam

    @property
    def in_keys(self) -> list[NestedKey]:
        return data_in_keys(self.encoder)

    def embed(self, triplets: TensorDictBase) -> TensorDictBase:
        """The encoder over every episode of ``[B, 3, T]`` triplets, flattened to ``[B * 3, T]``
        (whole episodes from a zero state, sampling ``z``)."""
        with set_recurrent_mode(True), set_exploration_type(ExplorationType.RANDOM):
            return self.encoder(triplets.flatten(0, 1).copy())

    def terms(self, embedding: torch.Tensor) -> TensorDictBase:
        """``loss_triplet`` (weighted by ``lambda``) and ``triplet`` from ``[B, 3, T, z]`` embeddings."""
        d = inverse_squared_softmax(embedding[:, 0], embedding[:, 1], embedding[:, 2]).mean()
        return TensorDict({"loss_triplet": self.lam * d, "triplet": d.detach()}, batch_size=[])

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        check_triplets(tensordict, "TripletLoss")
        flat = self.embed(tensordict)
        return self.terms(flat.get(self.tensor_keys.embedding).unflatten(0, tensordict.shape[:2]))

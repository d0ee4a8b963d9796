"""The Grover et al. 2018 baseline: a point embedding trained by imitation plus the triplet loss."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives.common import LossModule

from vom_torchrl.keys import OPPONENT_ACTION, OPPONENT_OBSERVATION
from vom_torchrl.modules.opponent_model import heads_cross_entropy
from vom_torchrl.objectives.triplet import LAMBDA, TripletLoss, check_triplets


class GroverLoss(LossModule):
    """Imitation ``-log pi(a_t | o_t, e_t)`` on every episode plus a :class:`TripletLoss` (``lambda``
    times eq. 4.4) on their embeddings.

    Input ``[B, 3, T]`` as :class:`TripletLoss` (reference, positive, negative episodes). The
    triplet term is the ``triplet`` submodule's, computed on the same encoder pass as the
    imitation term, which uses the episodes of all three roles; the embedding both read is the
    triplet's ``embedding`` key (``loss.triplet.set_keys(embedding=...)``).

    Args:
        encoder: a point encoder writing ``("embedding", "z")``
            (``make_opponent_encoder(task, point=True)``).
        policy_decoder: ``(z, o) -> action logits`` (:class:`ActionDecoder`).
        action_heads: the opponents' one-hot heads.

    Examples:
        >>> import torch
        >>> from vom_torchrl.modules.opponent_model import ActionDecoder, make_opponent_encoder
        >>> from vom_torchrl.tasks import get_task
        >>> task = get_task("speaker_listener")
        >>> B, T = 2, 5  # two (reference, positive, negative) rows of 5-step episodes, one speaker
        >>> n_act = task.opponent_action_dim
        >>> actions = torch.randint(n_act, (B, 3, T, 1))
        >>> triplets = TensorDict({("opponent", "observation"): torch.randn(B, 3, T, 1, task.opponent_obs_dim),
        ...                        ("opponent", "action"): torch.nn.functional.one_hot(actions, n_act).float(),
        ...                        "is_init": torch.arange(T).eq(0).unsqueeze(-1).expand(B, 3, T, 1)}, [B, 3, T])
        >>> encoder = make_opponent_encoder(task, z_dim=4, width=16, point=True)
        >>> loss = GroverLoss(encoder, ActionDecoder(task, 4, 16), task.opponent_action_heads)
        >>> sorted(k for k in loss(triplets).keys() if k.startswith("loss_"))
        ['loss_imitation', 'loss_triplet']
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = OPPONENT_OBSERVATION
        action: NestedKey = OPPONENT_ACTION

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_imitation", "loss_triplet", "triplet"]

    def __init__(self, encoder: TensorDictModuleBase, policy_decoder: nn.Module, action_heads: Sequence[int],
                 lam: float = LAMBDA) -> None:
        super().__init__()
        self.triplet = TripletLoss(encoder, lam)
        self.policy_decoder = policy_decoder
        self.action_heads = list(action_heads)

    @property
    def in_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.observation, self.tensor_keys.action, "is_init"]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        check_triplets(tensordict, "GroverLoss")
        flat = self.triplet.embed(tensordict)
        z = flat.get(self.triplet.tensor_keys.embedding)
        obs = flat.get(self.tensor_keys.observation).flatten(-2)
        action = flat.get(self.tensor_keys.action).flatten(-2)
        imitation = heads_cross_entropy(self.policy_decoder(z, obs), action, self.action_heads)
        terms = self.triplet.terms(z.unflatten(0, tensordict.shape[:2]))
        return TensorDict({"loss_imitation": imitation}, batch_size=[]).update(terms)

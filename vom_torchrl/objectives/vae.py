"""The beta-VAE loss of the opponent model (thesis eq. 4.2-4.3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from torchrl.objectives.common import LossModule

from vom_torchrl.keys import OPPONENT_ACTION, OPPONENT_OBSERVATION
from vom_torchrl.modules.opponent_model import heads_cross_entropy
from vom_torchrl.objectives.kl import gaussian_kl

#: thesis table 5.2
BETA = 0.01


def previous_step(x: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
    """``x_{t-1}`` along the time dim (-2 of ``[B, T, d]``), zero at every episode start."""
    prev = torch.cat([torch.zeros_like(x[:, :1]), x[:, :-1]], dim=1)
    return prev * (~is_init).to(x.dtype)


class VAELoss(LossModule):
    """Reconstruction of the opponents' trajectory plus ``beta`` times the KL to ``N(0, I)``.

    Over ``[B, T]`` episodes: ``z_t`` from the encoder (a reparameterised sample), then
    ``o_t ~ dec_o(z_t, o_{t-1}, a_{t-1})`` (squared error) and ``a_t ~ dec_a(z_t, o_t)``
    (cross-entropy per one-hot head), both averaged over steps, as eq. 4.3 factorises the
    trajectory likelihood.

    Args:
        encoder: writes ``loc``, ``scale`` and ``z`` under ``("embedding", ...)`` (e.g.
            :func:`vom_torchrl.modules.opponent_model.make_opponent_encoder`).
        obs_decoder, action_decoder: :class:`ObservationDecoder`, :class:`ActionDecoder`.
        action_heads: the opponents' one-hot heads, in the concatenated action's order.
        beta: the KL weight (0.01 in the thesis).

    Examples:
        >>> from vom_torchrl.modules.opponent_model import ActionDecoder, ObservationDecoder, make_opponent_encoder
        >>> from vom_torchrl.tasks import get_task
        >>> task = get_task("speaker_listener")
        >>> n_obs, n_act = task.opponent_obs_dim, task.opponent_action_dim
        >>> episodes = TensorDict({
        ...     ("opponent", "observation"): torch.randn(2, 5, 1, n_obs),
        ...     ("opponent", "action"): torch.eye(n_act)[torch.randint(n_act, (2, 5, 1))],
        ...     "is_init": (torch.arange(5) == 0).expand(2, 5).unsqueeze(-1),
        ... }, [2, 5])
        >>> loss = VAELoss(make_opponent_encoder(task, z_dim=4, width=16), ObservationDecoder(task, 4, 16),
        ...                ActionDecoder(task, 4, 16), task.opponent_action_heads, beta=0.01)
        >>> out = loss(episodes)
        >>> sorted(k for k in out.keys() if k.startswith("loss_")), bool(out["loss_kl"] == 0.01 * out["kl"])
        (['loss_kl', 'loss_reconstruction'], True)
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read from the episodes; rename them with ``set_keys``."""

        observation: NestedKey = OPPONENT_OBSERVATION
        action: NestedKey = OPPONENT_ACTION
        is_init: NestedKey = "is_init"
        loc: NestedKey = ("embedding", "loc")
        scale: NestedKey = ("embedding", "scale")
        z: NestedKey = ("embedding", "z")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_reconstruction", "loss_kl", "reconstruction_obs", "reconstruction_action", "kl"]

    def __init__(
        self,
        encoder: TensorDictModuleBase,
        obs_decoder: nn.Module,
        action_decoder: nn.Module,
        action_heads: Sequence[int],
        beta: float = BETA,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.obs_decoder = obs_decoder
        self.action_decoder = action_decoder
        self.action_heads = list(action_heads)
        self.beta = beta

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        return [keys.observation, keys.action, keys.is_init]

    def embed(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Run the encoder over ``[B, T]`` episodes (recurrent mode, sampling ``z``)."""
        with set_recurrent_mode(True), set_exploration_type(ExplorationType.RANDOM):
            return self.encoder(tensordict.copy())

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        embedded = self.embed(tensordict)
        z = embedded.get(keys.z)
        obs = tensordict.get(keys.observation).flatten(-2)
        action = tensordict.get(keys.action).flatten(-2)
        is_init = tensordict.get(keys.is_init)
        predicted_obs = self.obs_decoder(z, previous_step(obs, is_init), previous_step(action, is_init))
        recon_obs = (predicted_obs - obs).pow(2).sum(-1).mean()
        logits = self.action_decoder(z, obs)
        recon_action = heads_cross_entropy(logits, action, self.action_heads)
        loc, scale = embedded.get(keys.loc), embedded.get(keys.scale)
        kl = gaussian_kl(loc, scale, torch.zeros_like(loc), torch.ones_like(scale)).mean()
        return TensorDict(
            {
                "loss_reconstruction": recon_obs + recon_action,
                "loss_kl": self.beta * kl,
                "reconstruction_obs": recon_obs.detach(),
                "reconstruction_action": recon_action.detach(),
                "kl": kl.detach(),
            },
            batch_size=[],
        )

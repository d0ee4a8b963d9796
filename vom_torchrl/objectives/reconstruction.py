"""Agent modelling from local information, trained end to end: LIAM's reconstruction loss
(Papoudakis et al. 2021) and the thesis's one-step ELBO (chapter 6, future work 2).

A recurrent encoder reads the learner's own ``(o, a_{t-1}, r_{t-1})``; decoders from its embedding
reconstruct what the opponents saw and did. The decoders, and the opponent data they read, exist
in training only: at execution only the encoder runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives.common import LossModule

from vom_torchrl.errors import VomError
from vom_torchrl.keys import OPPONENT_ACTION, OPPONENT_OBSERVATION
from vom_torchrl.modules.opponent_model import data_in_keys, encode_episodes, heads_cross_entropy
from vom_torchrl.objectives.kl import gaussian_kl


class ReconstructionLoss(LossModule):
    """``w_o * MSE(o_opp) + w_a * CE(a_opp) + beta * KL(q(z | o, a, r) || N(0, I))`` per step.

    Over ``[B, T]`` whole episodes the encoder runs from a zero state at ``is_init`` (as execution
    computes it step by step) and writes ``z`` at each step; then

    * ``observation_decoder(z)`` predicts every opponent's observation (squared error, mean over
      its entries), when given;
    * ``action_decoder(z)``, or ``action_decoder(z, o_opp)`` with ``action_reads_observation``,
      predicts every opponent's one-hot action heads (cross-entropy summed over heads and opponents);
    * with ``beta > 0`` the encoder must be Gaussian and its KL to ``N(0, I)`` joins the loss.

    LIAM is ``beta = 0`` with both decoders; the one-step ELBO is the action decoder reading
    ``(z, o_opp)`` with ``beta > 0``. The gradient reaches encoder and decoders alike.

    Examples:
        >>> from vom_torchrl.modules import ConcatMLP
        >>> from vom_torchrl.modules.opponent_model import make_recurrent_encoder
        >>> encoder = make_recurrent_encoder([("agent", "observation")], 11, z_dim=4, width=16, prefix="liam",
        ...                                  point=True)
        >>> loss = ReconstructionLoss(encoder, [5], ConcatMLP(4, 3, 2, 16), ConcatMLP(4, 5, 2, 16))
        >>> sorted(map(str, loss.in_keys))[:2]
        ["('agent', 'observation')", "('opponent', 'action')"]
    """

    @dataclass
    class _AcceptedKeys:
        z: NestedKey = ("liam", "z")
        loc: NestedKey = ("liam", "loc")
        scale: NestedKey = ("liam", "scale")
        opponent_observation: NestedKey = OPPONENT_OBSERVATION
        opponent_action: NestedKey = OPPONENT_ACTION

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_reconstruction", "observation_error", "action_cross_entropy", "kl_prior"]

    def __init__(self, encoder: TensorDictModuleBase, action_heads: list[int], observation_decoder: nn.Module | None,
                 action_decoder: nn.Module, action_reads_observation: bool = False, observation_weight: float = 1.0,
                 action_weight: float = 1.0, beta: float = 0.0) -> None:
        super().__init__()
        if min(observation_weight, action_weight, beta) < 0:
            raise VomError(f"ReconstructionLoss weights must be at least 0, got observation {observation_weight}, "
                           f"action {action_weight}, beta {beta}")
        self.encoder = encoder
        self.observation_decoder = observation_decoder
        self.action_decoder = action_decoder
        self.action_heads = list(action_heads)
        self.action_reads_observation = action_reads_observation
        self.observation_weight, self.action_weight, self.beta = observation_weight, action_weight, beta
        prefix = encoder.out_keys[-1][0]  # the encoder writes (prefix, z) last
        self.set_keys(z=(prefix, "z"), loc=(prefix, "loc"), scale=(prefix, "scale"))

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = {*data_in_keys(self.encoder), "is_init", self.tensor_keys.opponent_action}
        if self.observation_decoder is not None or self.action_reads_observation:
            keys.add(self.tensor_keys.opponent_observation)
        return sorted(keys, key=str)

    def embed(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The encoder over ``[B, T]`` episodes from a zero state; its outputs at every step."""
        if not bool(tensordict.get("is_init")[:, 0].all()):
            raise VomError("ReconstructionLoss wants [B, T] sequences that start at episode starts (is_init at t=0)")
        return encode_episodes(self.encoder, tensordict)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        embedded = self.embed(tensordict)
        z = embedded.get(keys.z)
        opp_obs = tensordict.get(keys.opponent_observation, None)
        zero = z.new_zeros(())
        observation_error = zero
        if self.observation_decoder is not None:
            observation_error = (self.observation_decoder(z) - opp_obs.flatten(-2)).pow(2).mean()
        logits = (self.action_decoder(z, opp_obs.flatten(-2)) if self.action_reads_observation
                  else self.action_decoder(z))
        cross_entropy = heads_cross_entropy(logits, tensordict.get(keys.opponent_action).flatten(-2).float(),
                                            self.action_heads)
        kl = zero
        if self.beta > 0:
            loc, scale = embedded.get(keys.loc), embedded.get(keys.scale)
            kl = gaussian_kl(loc, scale, torch.zeros_like(loc), torch.ones_like(scale)).mean()
        loss = self.observation_weight * observation_error + self.action_weight * cross_entropy + self.beta * kl
        return TensorDict({"loss_reconstruction": loss, "observation_error": observation_error.detach(),
                           "action_cross_entropy": cross_entropy.detach(), "kl_prior": kl.detach()}, batch_size=[])

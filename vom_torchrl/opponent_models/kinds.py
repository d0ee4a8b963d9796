"""The kinds of opponent model, by name: what ``OpponentModelConfig.kind`` picks.

A kind is what differs between the thesis's VAE and Grover et al.'s baseline: the encoder, the
losses that train it and which of its outputs is the embedding. The rest of the stage (algorithm
1's triplet batches, the optimiser, the IICR, the files) is shared, so a new kind is one entry
here and no branch in :func:`vom_torchrl.opponent_models.train.train_opponent_model`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from vom_torchrl.modules.agentwise_encoder import agentwise_decoders, make_agentwise_encoder
from vom_torchrl.modules.opponent_model import ActionDecoder, ObservationDecoder, make_opponent_encoder
from vom_torchrl.objectives import GroverLoss, TripletLoss, VAELoss
from vom_torchrl.registry import Registry
from vom_torchrl.tasks import TaskSpec


class KindSettings(Protocol):
    """What a kind's factories read of the stage's settings (``OpponentModelConfig`` has them); a
    protocol, so that the registry needs nothing of the stage that looks it up."""

    z_dim: int
    width: int
    beta: float
    lam: float


EncoderFactory = Callable[[TaskSpec, KindSettings], TensorDictModuleBase]
LossesFactory = Callable[[TaskSpec, KindSettings, TensorDictModuleBase], Sequence[nn.Module]]


@dataclass(frozen=True)
class OpponentModelKind:
    """One kind of opponent model.

    Attributes:
        encoder: ``(task, config) -> encoder``. A saved model is rebuilt from the ``z_dim`` and
            ``width`` its manifest records, so the encoder's shape may depend on those only.
        losses: ``(task, config, encoder) -> modules`` that train the encoder: each is called on a
            ``[B, 3, T]`` batch of (reference, positive, negative) episodes (algorithm 1) and
            returns a TensorDict whose ``loss_*`` terms the trainer sums; wrap a loss over ``[B, T]``
            episodes in :class:`ReferenceEpisodes`. Each declares its outputs as ``out_keys``, as
            TorchRL's losses do: they name the optimiser group's terms before the first step.
        embedding_key: the encoder's output that is the embedding, read at each episode's last
            step for the IICR (eq. 5.3).
    """

    encoder: EncoderFactory
    losses: LossesFactory
    embedding_key: NestedKey


OPPONENT_MODELS: Registry[OpponentModelKind] = Registry("opponent model kind")


def register_opponent_model(name: str) -> Callable[[OpponentModelKind], OpponentModelKind]:
    """Add a kind under ``name``: ``register_opponent_model("mine")(OpponentModelKind(...))``; a
    second registration of a name is refused, not overwritten."""
    return OPPONENT_MODELS.register(name)


def get_opponent_model(name: str) -> OpponentModelKind:
    return OPPONENT_MODELS.lookup(name)


class ReferenceEpisodes(nn.Module):
    """A loss over ``[B, T]`` episodes, fed the reference episodes of the ``[B, 3, T]`` triplets:
    the VAE reconstructs single episodes, the positives and negatives serve the triplet term."""

    def __init__(self, loss: nn.Module) -> None:
        super().__init__()
        self.loss = loss
        self.out_keys = getattr(loss, "out_keys", [])  # the wrapped loss's; none is refused when trained

    def forward(self, triplets: TensorDictBase) -> TensorDictBase:
        return self.loss(triplets[:, 0])


def gaussian_encoder(task: TaskSpec, config: KindSettings) -> TensorDictModuleBase:
    """The thesis's embedding network: ``loc``, ``scale`` and a sample ``z`` per step."""
    return make_opponent_encoder(task, config.z_dim, config.width)


def point_encoder(task: TaskSpec, config: KindSettings) -> TensorDictModuleBase:
    """Grover et al.'s deterministic embedding: ``z`` only."""
    return make_opponent_encoder(task, config.z_dim, config.width, point=True)


def vae_losses(task: TaskSpec, config: KindSettings, encoder: TensorDictModuleBase) -> list[nn.Module]:
    """Reconstruction + beta * KL on the reference episodes, lambda * triplet on the sampled ``z``
    of all three (thesis eq. 4.5)."""
    # drawn before the observation decoder, as it always was: a seed still gives the model it gave
    action_decoder = ActionDecoder(task, config.z_dim, config.width)
    obs_decoder = ObservationDecoder(task, config.z_dim, config.width)
    vae = VAELoss(encoder, obs_decoder, action_decoder, task.opponent_action_heads, config.beta)
    return [ReferenceEpisodes(vae), TripletLoss(encoder, config.lam)]


def agentwise_encoder(task: TaskSpec, config: KindSettings) -> TensorDictModuleBase:
    """One embedding per opponent agent, each from that agent's own ``(o, a)``, one set of weights."""
    return make_agentwise_encoder(task, config.z_dim, config.width)


def agentwise_vae_losses(task: TaskSpec, config: KindSettings, encoder: TensorDictModuleBase) -> list[nn.Module]:
    """:func:`vae_losses` with each opponent agent decoded from its own ``z_i``; the triplet term
    on the agents' embeddings side by side (the team is what the pool's members differ in)."""
    obs_decoder, action_decoder = agentwise_decoders(task, config.z_dim, config.width)
    vae = VAELoss(encoder, obs_decoder, action_decoder, task.opponent_action_heads, config.beta)
    return [ReferenceEpisodes(vae), TripletLoss(encoder, config.lam)]


def grover_losses(task: TaskSpec, config: KindSettings, encoder: TensorDictModuleBase) -> list[nn.Module]:
    """Imitation + lambda * triplet (Grover et al. 2018)."""
    policy_decoder = ActionDecoder(task, config.z_dim, config.width)
    return [GroverLoss(encoder, policy_decoder, task.opponent_action_heads, config.lam)]


register_opponent_model("vae")(OpponentModelKind(gaussian_encoder, vae_losses, ("embedding", "loc")))
register_opponent_model("grover")(OpponentModelKind(point_encoder, grover_losses, ("embedding", "z")))
register_opponent_model("vae_agents")(OpponentModelKind(agentwise_encoder, agentwise_vae_losses, ("embedding", "loc")))

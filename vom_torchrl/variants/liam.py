"""LIAM (Papoudakis et al. 2021): a local encoder whose embedding decodes every opponent's
observation and action."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from tensordict.nn import TensorDictModuleBase

from vom_torchrl.config import NON_NEGATIVE, Interval
from vom_torchrl.modules.networks import ConcatMLP
from vom_torchrl.objectives.reconstruction import ReconstructionLoss
from vom_torchrl.tasks import TaskSpec
from vom_torchrl.variants.base import register_variant
from vom_torchrl.variants.local_encoder import LocalEncoderSettings, LocalEncoderVariant


@dataclass
class LiamSettings(LocalEncoderSettings):
    observation_weight: float = 1.0  # of the squared error on the opponents' observations

    limits: ClassVar[dict[str, Interval]] = {**LocalEncoderSettings.limits, "observation_weight": NON_NEGATIVE}


@register_variant
class Liam(LocalEncoderVariant, name="liam", point=True, settings_class=LiamSettings):
    """LIAM: decoders from the embedding to every opponent's observation and action (no prior)."""

    settings: LiamSettings

    def reconstruction_loss(self, encoder: TensorDictModuleBase, spec: TaskSpec) -> ReconstructionLoss:
        settings, n = self.settings, spec.n_opponents
        observation = ConcatMLP(settings.z_dim, n * spec.opponent_obs_dim, settings.decoder_depth,
                                settings.decoder_width)
        action = ConcatMLP(settings.z_dim, n * spec.opponent_action_dim, settings.decoder_depth, settings.decoder_width)
        return ReconstructionLoss(encoder, list(spec.opponent_action_heads), observation, action,
                                  observation_weight=settings.observation_weight, action_weight=settings.action_weight)

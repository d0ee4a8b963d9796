"""One-step inference, the thesis's future work 2: the ELBO with the local encoder as q(z | o, a, r)."""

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
class OneStepSettings(LocalEncoderSettings):
    beta: float = 1.0  # of KL(q(z | o, a, r) || N(0, I)), the ELBO's prior term

    limits: ClassVar[dict[str, Interval]] = {**LocalEncoderSettings.limits, "beta": NON_NEGATIVE}


@register_variant
class OneStep(LocalEncoderVariant, name="one_step", point=False, settings_class=OneStepSettings):
    """The thesis's one-step inference: q(z | o, a, r) with the decoder p(a_opp | o_opp, z) and a KL
    to N(0, I), weighted by ``beta``."""

    settings: OneStepSettings

    def reconstruction_loss(self, encoder: TensorDictModuleBase, spec: TaskSpec) -> ReconstructionLoss:
        settings, n = self.settings, spec.n_opponents
        action = ConcatMLP(settings.z_dim + n * spec.opponent_obs_dim, n * spec.opponent_action_dim,
                           settings.decoder_depth, settings.decoder_width)
        return ReconstructionLoss(encoder, list(spec.opponent_action_heads), None, action,
                                  action_reads_observation=True, action_weight=settings.action_weight,
                                  beta=settings.beta)

"""LossModules over TensorDicts: the policy's TD3, the opponent models' losses and
the local encoder's reconstruction loss.

Each is a TorchRL ``LossModule`` whose output holds ``loss_*`` terms, so any of them trains under the
same update mechanism (:class:`vom_torchrl.training.learner.Learner`).
"""

from __future__ import annotations

from vom_torchrl.objectives.grover import GroverLoss
from vom_torchrl.objectives.inference_kl import InferenceKLLoss
from vom_torchrl.objectives.reconstruction import ReconstructionLoss
from vom_torchrl.objectives.soft_update import ForeachSoftUpdate
from vom_torchrl.objectives.td3_gumbel import GumbelTD3Loss
from vom_torchrl.objectives.triplet import TripletLoss
from vom_torchrl.objectives.vae import VAELoss

__all__ = ["ForeachSoftUpdate", "GroverLoss", "GumbelTD3Loss", "InferenceKLLoss", "ReconstructionLoss", "TripletLoss",
           "VAELoss"]

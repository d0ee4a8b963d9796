"""The opponent model as a :class:`~vom_torchrl.training.learner.Learner`: the update mechanism the
policy and the inference network use, fed algorithm 1's triplet batches instead of a replay.

A kind's losses become one ``LossModule`` (:class:`OpponentModelLoss`), its ``loss_*`` terms one
optimiser group, and the dataset's triplet sampler the learner's replay (:class:`TripletBatches`).
So the opponent model takes its steps through the same mechanism as everything else that learns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.objectives import LossModule

from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.errors import VomError
from vom_torchrl.training.learner import Learner, OptimiserGroup

#: the learner's name: its logs read ``opponent_model/...``
OPPONENT_MODEL = "opponent_model"


def _out_keys(loss: nn.Module) -> list[str]:
    keys = getattr(loss, "out_keys", None)
    if not keys:
        raise VomError(f"an opponent-model loss must declare its outputs as out_keys, as TorchRL's losses do: "
                       f"{type(loss).__name__} has none")
    return [str(k) for k in keys]


class OpponentModelLoss(LossModule):
    """A kind's losses as one ``LossModule``: each is called on the same triplet batch and their
    outputs are merged. Two losses declaring one output name are refused when built, since one of
    the two would silently go untrained."""

    def __init__(self, losses: Sequence[nn.Module]) -> None:
        super().__init__()
        self.losses = nn.ModuleList(losses)
        keys: list[str] = []
        for loss in self.losses:
            mine = _out_keys(loss)
            if clash := sorted(set(keys) & set(mine)):
                raise VomError(f"two losses of the opponent model write {', '.join(clash)}")
            keys += mine
        self.out_keys = keys

    @property
    def loss_keys(self) -> tuple[str, ...]:
        return tuple(k for k in self.out_keys if k.startswith("loss_"))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = TensorDict({}, batch_size=[])
        for loss in self.losses:
            out.update(loss(tensordict))
        return out


class TripletBatches:
    """The opponent model's replay: algorithm 1's ``[B, 3, T]`` batches drawn from a fixed dataset
    with a seeded generator. Nothing is stored into it; its state is the generator's."""

    def __init__(self, dataset: OpponentDataset, rounds: int, generator: torch.Generator) -> None:
        self.dataset, self.rounds, self.generator = dataset, rounds, generator

    def __len__(self) -> int:
        return int((~self.dataset.held_out).sum())

    def extend(self, data: object) -> None:
        raise VomError("the opponent model trains on its dataset's episodes; nothing is stored into it")

    def sample(self) -> TensorDictBase:
        return self.dataset.triplets(self.rounds, self.generator)

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])


def opponent_model_learner(loss: OpponentModelLoss, batches: TripletBatches, lr: float) -> Learner:
    """Adam at ``lr`` on the sum of every ``loss_*`` term, as the stage always stepped it: without
    gradient clipping (an infinite bound scales every gradient by exactly 1) and with torch's default
    Adam, not the fused one (which differs by rounding), so that a seed still gives the model it gave."""
    if not loss.loss_keys:
        raise VomError(f"the opponent model has no loss_* terms to train: {', '.join(loss.out_keys)}")
    group = OptimiserGroup(OPPONENT_MODEL, loss.loss_keys, list(loss.parameters()), lr, grad_clip=math.inf,
                           fused=False)
    return Learner(OPPONENT_MODEL, loss, [group], batches, ready=lambda frames: True)

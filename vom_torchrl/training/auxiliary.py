"""Objectives trained beside TD3 on episode sequences, such as the inference network's KL."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch.nn.utils import clip_grad_norm_
from torchrl.objectives.common import LossModule

from vom_torchrl.data.replay import EpisodeReplay
from vom_torchrl.errors import VomError


@dataclass
class Auxiliary:
    """One extra loss with its own optimiser and its own episode replay.

    Every TD3 update is followed by one update of each auxiliary on ``[B, T]`` sequences, so a
    recurrent network sees whole episodes while the actor and critics see transitions.
    """

    name: str
    loss: LossModule
    loss_key: str
    optimiser: torch.optim.Optimizer
    replay: EpisodeReplay
    grad_clip: float
    #: metrics of freshly collected data, before the network trains on it: what it does on unseen episodes
    monitor: Callable[[TensorDictBase], dict[str, float]] | None = None

    def observe(self, batch: TensorDictBase) -> dict[str, float]:
        return {f"{self.name}/{k}": v for k, v in self.monitor(batch).items()} if self.monitor else {}

    def ready(self) -> bool:
        """Whether every sub-environment has stored at least one whole sequence."""
        replay = self.replay
        return len(replay) >= max(replay.num_envs * replay.seq_len, replay.num_sequences * replay.seq_len)

    def update(self) -> dict[str, float]:
        out = self.loss(self.replay.sample())
        value = out[self.loss_key]
        if not torch.isfinite(value):
            raise VomError(f"non-finite {self.name} {self.loss_key} ({value.item()}); the last good checkpoint is kept")
        self.optimiser.zero_grad()
        value.backward()
        clip_grad_norm_(self.optimiser.param_groups[0]["params"], self.grad_clip, foreach=True)
        self.optimiser.step()
        return {f"{self.name}/{k}": v.item() for k, v in out.items()}

    def state_dict(self) -> dict:
        """Loaded back by the loop: the loss with the learner (``load_learned``), the rest on resume."""
        return {"loss": self.loss.state_dict(), "optimiser": self.optimiser.state_dict(),
                "replay": self.replay.state_dict()}

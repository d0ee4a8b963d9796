"""Objectives trained beside TD3 on episode sequences, such as the inference network's KL."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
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
    #: the entries the replay keeps (the loss's inputs); None keeps whole batches
    keys: list[NestedKey] | None = None
    #: ``[num_envs, T]`` chunks stored (and trained on ``warm_start_updates`` times) before the run
    warm_start_data: Callable[[], Iterable[TensorDictBase]] | None = None
    warm_start_updates: int = 0

    def store(self, batch: TensorDictBase) -> None:
        self.replay.extend(batch.select(*self.keys) if self.keys is not None else batch)

    def warm_start(self) -> dict[str, float]:
        """Fill the replay with the warm-start episodes and train on them, once, before a fresh run.

        The episodes stay in the replay, so the run's own episodes join them rather than replace
        them until the ring buffer wraps: a small replay of the learner's own episodes alone is
        memorised (docs/design.md, "The inference network needs data").
        """
        if self.warm_start_data is None:
            return {}
        episodes = 0
        for chunk in self.warm_start_data():
            self.store(chunk)
            episodes += int(chunk["is_init"].sum())
        losses = [self.update() for _ in range(self.warm_start_updates)]
        metrics = {f"{self.name}/warm_start_episodes": float(episodes)}
        if losses:
            tail = losses[-min(100, len(losses)):]
            metrics.update({f"{k}_warm_start": sum(d[k] for d in tail) / len(tail) for k in tail[0]})
        return metrics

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

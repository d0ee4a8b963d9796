"""The actor: logits from (o, context), then one-hot actions by Gumbel-softmax or argmax."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from vom_torchrl.keys import ACTION, LOGITS, OBSERVATION
from vom_torchrl.modules.networks import THESIS_DEPTH, THESIS_WIDTH, ConcatMLP


class GumbelTemperature:
    """The Gumbel-softmax temperature of one policy, held once for every copy of its actor.

    TD3's target actor is a deep copy of the actor; it samples with the same temperature, so a
    copy shares this object instead of copying it. The value is a 0-d tensor set in place: a
    compiled loss reads it as an input and a schedule's change does not recompile it.

    Args:
        start: the temperature at frame 0 (the thesis samples at 1).
        end: where a linear anneal arrives after ``anneal_frames`` collected frames, then stays;
            None keeps ``start`` throughout.

    Examples:
        >>> t = GumbelTemperature(1.0, end=0.5, anneal_frames=100)
        >>> [t.at(f) for f in (0, 50, 100, 1000)]
        [1.0, 0.75, 0.5, 0.5]
    """

    def __init__(self, start: float = 1.0, end: float | None = None, anneal_frames: int = 0) -> None:
        self.start, self.end, self.anneal_frames = float(start), end, anneal_frames
        self.value = torch.tensor(self.start)

    def __deepcopy__(self, memo: dict) -> GumbelTemperature:
        return self

    def at(self, frames: int) -> float:
        if self.end is None or frames >= self.anneal_frames:
            return self.start if self.end is None else float(self.end)
        return self.start + (float(self.end) - self.start) * frames / self.anneal_frames

    def follow(self, frames: int) -> dict[str, float]:
        """Set the value for ``frames`` collected; what was set, for the log."""
        value = self.at(frames)
        self.value.fill_(value)
        return {"train/gumbel_temperature": value}


class GumbelOneHot(nn.Module):
    """One-hot heads from logits: a hard Gumbel-softmax sample when exploring, argmax otherwise.

    The hard sample is straight-through (Jang et al. 2017): its value is one-hot, its gradient is
    the soft sample's, which is what lets TD3's deterministic policy gradient reach a discrete
    actor. Exploration follows TorchRL's ``set_exploration_type``: ``RANDOM`` samples, anything
    else (``DETERMINISTIC``, ``MODE``) takes the argmax.
    """

    def __init__(self, heads: Sequence[int], temperature: float | GumbelTemperature = 1.0) -> None:
        super().__init__()
        self.heads = list(heads)
        self.temperature = temperature if isinstance(temperature, GumbelTemperature) else GumbelTemperature(temperature)

    def forward(self, logits: torch.Tensor) -> torch.Tensor:
        sample = exploration_type() in (ExplorationType.RANDOM, None)
        parts = []
        for head in logits.split(self.heads, dim=-1):
            if sample:
                # torch types tau as a float; it only divides by it, and a 0-d tensor divides the same
                parts.append(F.gumbel_softmax(head, tau=self.temperature.value, hard=True))  # type: ignore[arg-type]
            else:
                parts.append(F.one_hot(head.argmax(-1), head.shape[-1]).to(head.dtype))
        return torch.cat(parts, dim=-1)


def make_actor(
    obs_dim: int,
    heads: Sequence[int],
    context_keys: Sequence[NestedKey] = (),
    context_dim: int = 0,
    depth: int = THESIS_DEPTH,
    width: int = THESIS_WIDTH,
    temperature: float | GumbelTemperature = 1.0,
) -> TensorDictSequential:
    """``(o, *context) -> logits -> action``, as one module a collector and a loss can both run."""
    logits = TensorDictModule(
        ConcatMLP(obs_dim + context_dim, sum(heads), depth, width),
        in_keys=[OBSERVATION, *context_keys],
        out_keys=[LOGITS],
    )
    sampler = TensorDictModule(GumbelOneHot(heads, temperature), in_keys=[LOGITS], out_keys=[ACTION])
    return TensorDictSequential(logits, sampler)

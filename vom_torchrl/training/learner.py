"""One update mechanism for any TorchRL ``LossModule``: optimiser groups over its ``loss_*`` terms.

A :class:`Learner` is a loss, the optimiser groups that own its ``loss_*`` terms (BenchMARL's
optimiser groups), an optional target updater and the replay it samples from. The training loop
knows nothing else: the policy's TD3 (or SAC) and the inference network's KL are two learners,
each with its own replay, stepped one after the other at every update.

One update: the loss runs once, the sum of every ``loss_*`` term is backpropagated once, and each
group whose interval has come clips its gradient and steps; then the targets move. One backward
before any step is what TD3-style losses need (the actor term reads the critics' current weights
through detached copies, so a step before its backward would change what it was computed with);
it is correct whenever a term puts gradient only on its own group's parameters, which
:meth:`Learner.check_terms` cannot see and the loss modules of TorchRL and this package guarantee.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torch.nn.utils import clip_grad_norm_
from torchrl.objectives import LossModule, SoftUpdate

from vom_torchrl.data.replay import Replay
from vom_torchrl.errors import VomError


@dataclass
class OptimiserGroup:
    """One optimiser and the ``loss_*`` terms it steps.

    ``every``: the group steps at updates ``0, every, 2 * every, ...`` (TD3's delayed actor);
    ``grad_clip``: the gradient norm of the group's parameters is clipped to it before each step.
    """

    name: str
    loss_keys: tuple[str, ...]
    params: list[nn.Parameter]
    lr: float
    grad_clip: float
    every: int = 1
    # fused: Adam's step as one kernel over every parameter (the same update as the default one up
    # to rounding, in about half the time on one CPU thread at the thesis's sizes)
    fused: bool = True
    optimiser: torch.optim.Optimizer = field(init=False)

    def __post_init__(self) -> None:
        if self.every < 1:
            raise VomError(f"optimiser group {self.name!r}: every must be at least 1, got {self.every}")
        self.optimiser = torch.optim.Adam(self.params, lr=self.lr, fused=self.fused)

    def due(self, update_index: int) -> bool:
        return update_index % self.every == 0

    def step(self) -> None:
        clip_grad_norm_(self.params, self.grad_clip, foreach=True)
        self.optimiser.step()


@dataclass
class Learner:
    """A loss with its optimiser groups, target updater and replay: what the loop steps.

    Args:
        name: names the learner in checkpoints and logs (``policy``, ``inference``).
        loss: any ``LossModule`` whose output holds ``loss_*`` terms.
        groups: every ``loss_*`` term of ``loss`` belongs to exactly one group.
        replay: what :meth:`update` samples from; :meth:`store` fills it with collected batches.
        target_updater: moved after every update (``SoftUpdate``), or None.
        keys: the entries the replay keeps (the loss's inputs; one a batch lacks is skipped):
            a replay of whole batches would also keep the recurrent states and the opponents'
            data, several times the memory; None keeps whole batches.
        ready: whether the replay holds enough to sample from, given the frames collected so far.
        monitor: metrics of freshly collected data, before the learner trains on it.
        warm_start_data: ``[num_envs, T]`` chunks stored, and trained on ``warm_start_updates``
            times, before the first frame of a fresh run.
        prepare: turns a sample (or a given batch) into the loss's input, e.g. recomputes the
            context of sampled episodes with the current networks (``InferenceContext``).
        every: the learner updates at the loop's updates ``0, every, 2 * every, ...``: an
            auxiliary whose network need not move as often as the policy's costs that much less.
        compute_loss: what :meth:`update` calls to compute the loss: ``loss`` itself when None, or
            a compiled forward of it (:mod:`vom_torchrl.training.compile`); ``loss`` stays the
            module whose weights a checkpoint saves.
        schedule: settings that follow the frames collected (the Gumbel temperature's anneal),
            called with the frames so far before each batch is collected and trained on; returns
            what it set, for the log. A function of frames only, so a resumed run sets the same.
    """

    name: str
    loss: LossModule
    groups: list[OptimiserGroup]
    replay: Replay
    ready: Callable[[int], bool]
    target_updater: SoftUpdate | None = None
    keys: list[NestedKey] | None = None
    monitor: Callable[[TensorDictBase], dict[str, float]] | None = None
    warm_start_data: Callable[[], Iterable[TensorDictBase]] | None = None
    warm_start_updates: int = 0
    prepare: Callable[[TensorDictBase], TensorDictBase] | None = None
    every: int = 1
    compute_loss: Callable[[TensorDictBase], TensorDictBase] | None = None
    schedule: Callable[[int], dict[str, float]] | None = None
    _owner: dict[str, OptimiserGroup] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.every < 1:
            raise VomError(f"learner {self.name!r}: every must be at least 1, got {self.every}")
        if self.compute_loss is None:
            self.compute_loss = self.loss
        self._owner = {}
        for group in self.groups:
            for key in group.loss_keys:
                if key in self._owner:
                    raise VomError(f"learner {self.name!r}: {key} belongs to groups {self._owner[key].name!r} "
                                   f"and {group.name!r}")
                self._owner[key] = group

    def due(self, update_index: int) -> bool:
        """Whether the loop's update ``update_index`` updates this learner."""
        return update_index % self.every == 0

    @property
    def optimisers(self) -> dict[str, torch.optim.Optimizer]:
        return {g.name: g.optimiser for g in self.groups}

    def check_terms(self, out: TensorDictBase) -> list[str]:
        """The output's ``loss_*`` terms, refusing one that no group owns (it would never train)."""
        terms = [k for k in out.keys() if isinstance(k, str) and k.startswith("loss_")]
        orphans = [k for k in terms if k not in self._owner]
        if orphans:
            raise VomError(f"learner {self.name!r}: {', '.join(orphans)} belong to no optimiser group "
                           f"(groups: {', '.join(f'{g.name}={list(g.loss_keys)}' for g in self.groups)})")
        return terms

    def store(self, batch: TensorDictBase) -> None:
        self.replay.extend(batch.select(*self.keys, strict=False) if self.keys is not None else batch)

    def update(self, update_index: int, batch: TensorDictBase | None = None) -> TensorDictBase:
        """One gradient step on ``batch`` (default: a sample of the replay); returns the loss's
        detached scalar outputs."""
        batch = self.replay.sample() if batch is None else batch
        assert self.compute_loss is not None  # __post_init__ sets it
        out = self.compute_loss(self.prepare(batch) if self.prepare is not None else batch)
        terms = self.check_terms(out)
        for group in self.groups:
            group.optimiser.zero_grad()
        sum(out.get(k) for k in terms).backward()
        for group in self.groups:
            if group.due(update_index):
                group.step()
        if self.target_updater is not None:
            self.target_updater.step()
        return TensorDict({k: v.detach() for k, v in out.items() if isinstance(k, str) and v.ndim == 0}, batch_size=[])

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
        metrics = {f"{self.name}/warm_start_episodes": float(episodes)}
        if self.warm_start_updates:
            outs = [self.update(i) for i in range(self.warm_start_updates)]
            tail = mean_outputs(TensorDict.stack(outs[-min(100, len(outs)):]), self.name)  # = torch.stack
            metrics.update({f"{k}_warm_start": v for k, v in tail.items()})
        return metrics

    def observe(self, batch: TensorDictBase) -> dict[str, float]:
        return {f"{self.name}/{k}": v for k, v in self.monitor(batch).items()} if self.monitor else {}

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(), "optimisers": {k: o.state_dict() for k, o in self.optimisers.items()},
                "replay": self.replay.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Optimisers and replay of a checkpoint (the loss is loaded with the learned weights); each
        optimiser keeps its group's learning rate, which a resumed run may have changed."""
        if set(state["optimisers"]) != set(self.optimisers):
            raise VomError(f"learner {self.name!r}: the checkpoint has optimisers {sorted(state['optimisers'])}, "
                           f"this run builds {sorted(self.optimisers)}")
        for group in self.groups:
            group.optimiser.load_state_dict(state["optimisers"][group.name])
            for param_group in group.optimiser.param_groups:  # a resumed run may change its rate
                param_group["lr"] = group.lr
        self.replay.load_state_dict(state["replay"])


def mean_outputs(stacked: TensorDictBase, prefix: str) -> dict[str, float]:
    """The mean of each scalar output over a batch of updates (``torch.stack`` of their outputs),
    read once: one sync per batch, not one per update."""
    means = cast(TensorDictBase, stacked.apply(lambda v: v.float().mean(0), batch_size=[]))
    return {f"{prefix}/{k}": cast(torch.Tensor, v).item() for k, v in means.items()}


def first_non_finite(stacked: TensorDictBase, updates: list[int]) -> tuple[str, int, float] | None:
    """The earliest ``loss_*`` term that went non-finite in a batch of updates (``torch.stack`` of
    their outputs, made at the loop's ``updates``): (term, update, value)."""
    terms = sorted(k for k in stacked.keys() if isinstance(k, str) and k.startswith("loss_"))
    bad = torch.stack([~torch.isfinite(stacked.get(k)) for k in terms], -1)  # [updates, terms]
    rows = bad.any(-1).nonzero()
    if not rows.numel():
        return None
    i = int(rows[0, 0])
    term = terms[int(bad[i].nonzero()[0, 0])]
    return term, updates[i], stacked.get(term)[i].item()

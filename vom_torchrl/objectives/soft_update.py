"""TorchRL's ``SoftUpdate`` with one foreach lerp for all targets.

``SoftUpdate.step`` lerps the targets one TensorDict per network; at the thesis's network sizes
its bookkeeping cost twice the lerp itself, about 0.3 ms of every update
(``benchmarks/train_throughput.py``). This one gathers the same (target, source) leaves and moves
them in one foreach lerp (``vom_torchrl._compat``): the same update, ``target <- target + tau * (source - target)``.
The leaves are gathered at every step, not cached, so that a loss whose parameters were loaded
from a checkpoint is always the one moved.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import cast

import torch
from torchrl.objectives import SoftUpdate

from vom_torchrl._compat import foreach_lerp_, soft_update_pairs


class ForeachSoftUpdate(SoftUpdate):
    """``SoftUpdate(loss, tau=...)``, stepped with one foreach lerp over every target leaf.

    Examples:
        >>> from vom_torchrl.modules import make_actor, make_critic
        >>> from vom_torchrl.objectives import GumbelTD3Loss
        >>> loss = GumbelTD3Loss(make_actor(3, [5], depth=2, width=8), make_critic(3, 5, depth=2, width=8))
        >>> updater = ForeachSoftUpdate(loss, tau=0.5)
        >>> with torch.no_grad():
        ...     _ = loss.actor_network_params.apply(lambda p: p.add_(1.0))
        >>> before = loss.target_actor_network_params.clone()
        >>> updater.step()
        >>> moved = loss.target_actor_network_params - before
        >>> bool(torch.allclose(moved.get(("module", "0", "module", "net", "0", "bias")), torch.tensor(0.5)))
        True
    """

    @torch.no_grad()
    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError(f"{type(self).__name__} must be initialized (init_()) before step()")
        sources: list[torch.Tensor] = []
        targets: list[torch.Tensor] = []
        for source, target in soft_update_pairs(self):  # their leaves: tensors
            sources += cast(Iterable[torch.Tensor], source.values(True, True))
            targets += cast(Iterable[torch.Tensor], target.values(True, True))
        if any(t.requires_grad for t in targets):
            raise RuntimeError("a target parameter is part of a graph")
        foreach_lerp_(targets, sources, 1 - self.eps)

"""Every private TorchRL and torch API the project leans on, in one place.

Each one is used because the public path costs measurably more (``benchmarks/train_throughput.py``)
or does not exist. A TorchRL or torch upgrade that renames or drops one breaks this module's import
or one of its four small functions, not a loss module somewhere below: when upgrading, read this
file against the new release's source first.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule, SoftUpdate
from torchrl.objectives.utils import _cache_values, _vmap_func

#: the releases every entry below was read against (``tests/test_compat.py`` checks the installed ones)
CHECKED_AGAINST = {"torchrl": "0.15", "torch": "2.13"}

#: TorchRL's per-call cache of a loss's derived parameter views (``LossModule``'s own idiom)
cache_values = _cache_values
#: TorchRL's ``vmap`` of a module over stacked parameters, as ``LossModule`` builds its critics
vmap_func = _vmap_func


def clear_weakrefs(loss: LossModule, tensordict: TensorDictBase, *names: str) -> None:
    """Drop the weak references ``loss`` keeps to its functional parameters after a forward, as
    TorchRL's own losses do at the end of ``forward`` (they otherwise pin the last graph)."""
    loss._clear_weakrefs(tensordict, *names)


def soft_update_pairs(updater: SoftUpdate) -> Iterator[tuple[TensorDictBase, TensorDictBase]]:
    """``(source, target)`` parameter TensorDicts of every network a ``SoftUpdate`` moves."""
    for key, source in updater._sources.items():
        yield source, updater._targets.get(f"target_{key}")


def foreach_lerp_(targets: list[torch.Tensor], sources: list[torch.Tensor], weight: float) -> None:
    """``target <- target + weight * (source - target)`` for every pair, in one fused kernel."""
    torch._foreach_lerp_(targets, sources, weight)

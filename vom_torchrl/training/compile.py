"""``compile: true``: the policy learner's loss through ``torch.compile``, or eager where it cannot be.

The loss's forward is compiled, not the module: ``Learner.loss`` stays the module whose weights a
checkpoint saves (a compiled module would prefix every key with ``_orig_mod.``), and only what
``Learner.update`` calls changes. Both shipped losses (``GumbelTD3Loss``, TorchRL's
``DiscreteSACLoss``) trace as one graph with no break once their first call has run.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule

from vom_torchrl.errors import first_line

LossFunction = Callable[[TensorDictBase], TensorDictBase]

#: inductor's options: ``fallback_random`` draws the loss's noise (the Gumbel sample, SAC's
#: actions) from eager's generator, so that a compiled run draws the numbers an eager one does
OPTIONS: dict[str, Any] = {"fallback_random": True}


def loss_function(loss: LossModule, compile: bool) -> LossFunction:
    """What a learner calls to compute ``loss``: the module itself, or its compiled forward."""
    return CompiledLoss(loss) if compile else loss


class CompiledLoss:
    """``loss``'s forward compiled after one eager call, falling back to eager with one line.

    The first call runs eagerly: it makes what a loss builds on first use (``GumbelTD3Loss``'s
    copy of the actor bound to the target parameters, a ``deepcopy`` that would break the graph),
    and it shows that the loss runs on this data, so that an error of the first compiled call is
    the compiler's (no C++ compiler, a platform dynamo does not support): that one says so on
    stderr and the learner runs eager from then on. A later error is the loss's and is raised.
    """

    def __init__(self, loss: LossModule) -> None:
        self.loss = loss
        self._call: LossFunction = self._eager_first

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        return self._call(batch)

    def _eager_first(self, batch: TensorDictBase) -> TensorDictBase:
        out = self.loss(batch)
        self._call = self._compiled_first
        return out

    def _compiled_first(self, batch: TensorDictBase) -> TensorDictBase:
        try:
            # static shapes: a learner's batches keep theirs, and a second learner of another batch
            # size in the process gets a graph of its own rather than a dynamic one for both
            compiled = torch.compile(self.loss.forward, dynamic=False, options=OPTIONS)
            out = compiled(batch)
        except Exception as err:  # the compiler raises many types; after the eager call, any is its
            print(f"compile: unavailable here ({first_line(err)}); the learner runs eager", file=sys.stderr)
            self._call = self.loss
            return self.loss(batch)
        self._call = compiled
        return out

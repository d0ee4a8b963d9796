"""The variant registry: what each variant conditions the actor and critics on.

A variant is a wiring, not a new algorithm: every variant trains with :class:`GumbelTD3Loss`; it
only decides the context ``z`` that joins the observation. Register a new one with
:func:`register_variant` and select it in a recipe with ``variant: NAME``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey

from vom_torchrl.errors import VomError
from vom_torchrl.modules.context import CONTEXT, OpponentIdOneHot
from vom_torchrl.opponents.pool import OpponentPool


@dataclass(frozen=True)
class Context:
    """The context a variant feeds to actor and critics: a module computing it, its key and width."""

    module: TensorDictModule | None = None
    keys: tuple[NestedKey, ...] = ()
    dim: int = 0


ContextFactory = Callable[[OpponentPool], Context]
VARIANTS: dict[str, ContextFactory] = {}


def register_variant(name: str) -> Callable[[ContextFactory], ContextFactory]:
    def add(factory: ContextFactory) -> ContextFactory:
        VARIANTS[name] = factory
        return factory

    return add


@register_variant("nom")
def no_model(pool: OpponentPool) -> Context:
    """NOM: the learner's observation only."""
    return Context()


@register_variant("oracle_id")
def oracle_id(pool: OpponentPool) -> Context:
    """The one-hot id of the playing opponent: an upper bound that no opponent model can pass."""
    return Context(OpponentIdOneHot(len(pool)), (CONTEXT,), len(pool))


def get_variant(name: str, pool: OpponentPool) -> Context:
    if name not in VARIANTS:
        raise VomError(f"unknown variant {name!r}; known variants: {', '.join(VARIANTS)}")
    return VARIANTS[name](pool)

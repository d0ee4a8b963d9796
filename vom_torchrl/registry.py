"""Named registries (variants, learners): one way to register an entry and to look one up.

A registry is a ``dict`` from name to factory. Registering a taken name is refused rather than
silently replacing the first entry (two modules defining the same variant is a bug to hear about),
and looking up an unknown name lists the known ones.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

from vom_torchrl.errors import VomError

T = TypeVar("T")


class Registry(dict[str, T], Generic[T]):
    """``name -> factory`` for one ``kind`` of thing (used in messages: "variant", "learner")."""

    def __init__(self, kind: str) -> None:
        super().__init__()
        self.kind = kind

    def register(self, name: str) -> Callable[[T], T]:
        """A decorator that adds its function under ``name``."""
        def add(factory: T) -> T:
            if name in self:
                article = "an" if self.kind[0] in "aeiou" else "a"
                raise VomError(f"{article} {self.kind} named {name!r} is registered already ({self[name].__module__})")
            self[name] = factory
            return factory

        return add

    @classmethod
    def of(cls, kind: str, entries: dict[str, T]) -> Registry[T]:
        """A registry holding ``entries`` (a shipped table), each registered as any other would be."""
        registry: Registry[T] = cls(kind)
        for name, entry in entries.items():
            registry.register(name)(entry)
        return registry

    def lookup(self, name: str) -> T:
        if name not in self:
            raise VomError(f"unknown {self.kind} {name!r}; known {self.kind}s: {', '.join(self)}")
        return self[name]

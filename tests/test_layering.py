"""The floors of docs/design.md hold: no module imports from a floor above its own, and no two
rooms (folders, or top-level modules) import each other, directly or round a longer circle."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "vom_torchrl"
#: docs/design.md's table: the floor of every room (a top-level module, a sub-package, or a folder
#: inside one that sits on a floor of its own)
FLOORS = {
    "_compat": 0, "extras": 0, "errors": 0, "io": 0, "config": 0, "keys": 0, "registry": 0, "provenance": 0,
    "tasks": 1,
    "opponents": 2,
    "envs": 3, "modules": 3, "objectives": 3, "data": 3, "evaluation": 3,
    "training": 4, "opponent_models": 4,
    "variants": 5, "pretraining": 5,
    "train": 6,
    "pipeline": 7, "tour": 7, "results": 7, "eval": 7,
    "sweep": 8, "cli": 8, "crossplay": 8,
}


def room_of(parts: tuple[str, ...]) -> str:
    """The longest FLOORS key that ``parts`` (a module's path inside the package) starts with."""
    for depth in range(len(parts), 0, -1):
        key = "/".join(parts[:depth]).removesuffix(".py")
        if key in FLOORS:
            return key
    raise KeyError(f"{'/'.join(parts)} sits in no room of FLOORS (docs/design.md)")


def _imports() -> list[tuple[str, str, str]]:
    """(importing file, its room, the imported room) for every import of the package by itself."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(PACKAGE)
        if relative.name == "__init__.py" and len(relative.parts) == 1:
            continue
        own = room_of(relative.parts if relative.name != "__init__.py" else relative.parts[:-1])
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("vom_torchrl."):
                found.append((str(relative), own, room_of(tuple(node.module.split(".")[1:]))))
    return found


def test_every_import_goes_down_or_sideways() -> None:
    bad = [f"{file} (floor {FLOORS[own]}) imports room {target} (floor {FLOORS[target]})"
           for file, own, target in _imports() if FLOORS[target] > FLOORS[own]]
    assert not bad, "\n".join(bad)


def test_no_circle_between_rooms() -> None:
    arrows: dict[str, set[str]] = {}
    for _, own, target in _imports():
        if own != target:
            arrows.setdefault(own, set()).add(target)

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in arrows.get(start, ()):
            if nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt})):
                return True
        return False

    circles = sorted(f"{a} -> {b} -> ... -> {a}" for a in arrows for b in arrows[a] if reaches(b, a, {b}))
    assert not circles, "\n".join(circles)


def test_every_room_says_what_lives_there() -> None:
    silent = [str(init.relative_to(PACKAGE)) for init in sorted(PACKAGE.rglob("__init__.py"))
              if ast.get_docstring(ast.parse(init.read_text())) is None]
    assert not silent, f"folders without a docstring in __init__.py: {silent}"

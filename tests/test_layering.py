"""The floors of docs/design.md hold: no module imports from a floor above its own."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "vom_torchrl"
#: docs/design.md's table: the floor of every top-level module or sub-package
FLOORS = {
    "_compat": 0, "extras": 0, "errors": 0, "io": 0, "config": 0, "keys": 0, "registry": 0, "provenance": 0,
    "tasks": 1,
    "opponents": 2,
    "envs": 3, "modules": 3, "objectives": 3, "data": 3, "evaluation": 3,
    "training": 4,
    "pipeline": 5, "tour": 5, "results": 5, "eval": 5,
    "sweep": 6, "cli": 6, "crossplay": 6,
}


def _part(module: str) -> str:
    return module.split(".")[1]


def test_every_import_goes_down_or_sideways() -> None:
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(PACKAGE)
        if relative.name == "__init__.py" and len(relative.parts) == 1:
            continue
        own = FLOORS[relative.parts[0].removesuffix(".py")]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("vom_torchrl."):
                target = FLOORS[_part(node.module)]
                if target > own:
                    bad.append(f"{relative} (floor {own}) imports {node.module} (floor {target})")
    assert not bad, "\n".join(bad)

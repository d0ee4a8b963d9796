"""Recipe loading: YAML files merged over a typed schema, with one-line errors for bad keys.

Every job has a dataclass (the schema, its types and generic defaults) and may have an embedded
default recipe shipped in the package (``vom_torchrl/recipes``, linked as ``recipes/`` in the
repository): the one place its values are written. A user's recipe and ``key=value`` overrides go
on top and change only what they name; a key that the dataclass does not have stops the job.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vom_torchrl.errors import VomError

T = TypeVar("T")


#: the shipped recipes; the embedded defaults of ``vom run`` and ``vom pretrain-pool`` among them
RECIPES = Path(__file__).parent / "recipes"


def load_config(default: T, path: str | Path | Sequence[str | Path | None] | None = None,
                overrides: list[str] | None = None) -> T:
    """``default`` updated by the recipe at ``path`` (or by several, in order; None entries are
    skipped) and then by ``key=value`` overrides."""
    config = OmegaConf.structured(default)
    paths = [path] if path is None or isinstance(path, (str, Path)) else list(path)
    layers = [layer for p in paths if p is not None for layer in _recipe_layers(Path(p))]
    if overrides:
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise VomError(f"overrides must look like key=value, got {' '.join(bad)}")
        layers.append(OmegaConf.from_dotlist(overrides))
    for layer in layers:
        try:
            config = OmegaConf.merge(config, layer)
        except OmegaConfBaseException as err:
            raise VomError(f"bad config: {_first_line(err)}") from None
    return OmegaConf.to_object(config)  # type: ignore[return-value]


def _recipe_layers(path: Path, seen: tuple[Path, ...] = ()) -> list[Any]:
    """A recipe and the recipes it builds on: ``base: other.yaml`` (relative to the recipe) first."""
    if not path.is_file():
        raise VomError(f"recipe not found: {path}")
    if path.resolve() in seen:
        raise VomError(f"recipe {path} builds on itself through 'base'")
    try:
        layer = OmegaConf.load(path)
    except (OmegaConfBaseException, OSError, ValueError) as err:
        raise VomError(f"cannot read recipe {path}: {_first_line(err)}") from None
    base = layer.pop("base", None)
    below = _recipe_layers(path.parent / str(base), (*seen, path.resolve())) if base is not None else []
    return [*below, layer]


def import_modules(names: list[str]) -> None:
    """Import the user's modules a recipe names under ``imports:`` (their registrations of variants
    and learners run on import), in this process and, given the same config, in every worker."""
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise VomError(f"imports: cannot import {name!r}: {_first_line(err)}") from None


def _first_line(err: Exception) -> str:
    return str(err).strip().splitlines()[0]

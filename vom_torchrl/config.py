"""Recipe loading: YAML files merged over a typed schema, with one-line errors for bad keys.

Every job has a dataclass: its schema, every default (the one place each is written) and a comment
on each key. A job may have an embedded default recipe shipped in the package (``vom_torchrl/recipes``,
linked as ``recipes/`` in the repository), which carries only what that job changes; a user's recipe
and ``key=value`` overrides go on top and change only what they name (``tests/test_recipes.py``
refuses a recipe that restates a default). A key that the dataclass does not have stops the job, and
so does a value outside the range its dataclass declares (:class:`Interval`, :func:`check_values`).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vom_torchrl.errors import VomError, first_line

T = TypeVar("T")


#: the shipped recipes; the embedded defaults of ``vom run`` and ``vom pretrain-pool`` among them
RECIPES = Path(__file__).parent / "recipes"


def load_config(default: T, path: str | Path | Sequence[str | Path | None] | None = None,
                overrides: list[str] | None = None, run_imports: bool = True) -> T:
    """``default`` updated by the recipe at ``path`` (or by several, in order; None entries are
    skipped) and then by ``key=value`` overrides; the modules under its ``imports:`` are imported
    (``run_imports``), so that the user's kinds are registered to be checked."""
    config = OmegaConf.structured(default)
    paths = [path] if path is None or isinstance(path, (str, Path)) else list(path)
    layers = [layer for p in paths if p is not None for layer in _recipe_layers(Path(p))]
    if overrides:
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise VomError(f"overrides must look like key=value, got {' '.join(bad)}")
        layers.extend(_override_layer(o) for o in overrides)
    for layer in layers:
        try:
            config = OmegaConf.merge(config, layer)
        except OmegaConfBaseException as err:
            raise VomError(f"bad config: {_keyed_first_line(err)}") from None
        except TypeError as err:  # a mapping put where a list was, under a free-form (dict[str, Any]) key
            keys = ", ".join(str(k) for k in layer) if isinstance(layer, DictConfig) else "?"
            raise VomError(f"bad config at {keys}: {first_line(err)} (a mapping and a list)") from None
    try:
        loaded = OmegaConf.to_object(config)
    except OmegaConfBaseException as err:  # an interpolation such as ${nope} fails only here
        raise VomError(f"bad config: {_keyed_first_line(err)}") from None
    if run_imports:
        import_modules(getattr(loaded, "imports", []))
    check_values(loaded)
    return loaded  # type: ignore[return-value]


def load_saved_config(default: T, path: str | Path, overrides: list[str] | None = None) -> T:
    """A config a run folder saved, read without importing the modules its ``imports:`` names.

    Those record what the run imported; they run only from a recipe the user passes on the command
    line (:func:`load_config`), never from a folder, where anyone may have planted a config. A user
    variant such a run needs must already be registered by the command's own imports.
    """
    return load_config(default, path, overrides, run_imports=False)


@dataclass(frozen=True)
class Interval:
    """The values a numeric key may take, declared beside the key in its config dataclass
    (``limits``) and checked as the recipe is read, before anything is built."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False  # (low, ...: low itself is refused
    high_open: bool = False

    def holds(self, value: float) -> bool:
        if isinstance(value, float) and not math.isfinite(value):  # nan, or an inf rate or size
            return False
        above = self.low is None or (value > self.low if self.low_open else value >= self.low)
        below = self.high is None or (value < self.high if self.high_open else value <= self.high)
        return above and below

    def __str__(self) -> str:
        if self.high is None:
            return f"above {_number(self.low)}" if self.low_open else f"at least {_number(self.low)}"
        return (f"in {'(' if self.low_open else '['}{_number(self.low)}, {_number(self.high)}"
                f"{')' if self.high_open else ']'}")


def _number(bound: float | None) -> str:
    return str(bound) if isinstance(bound, int) else f"{bound:g}"


#: the ranges most keys share
COUNT = Interval(1)  # a positive count: sizes, budgets, episodes
NON_NEGATIVE = Interval(0)
SEED = Interval(0, 2**63 - 1)  # any seed a 64-bit generator takes; simulators get a fitted one
POSITIVE = Interval(0, low_open=True)  # learning rates
UNIT = Interval(0, 1, low_open=True)  # discounts, soft-update rates: (0, 1]
FRACTION = Interval(0, 1, high_open=True)  # a share held out: [0, 1)
PROBABILITY = Interval(0, 1)  # [0, 1]


def check_values(config: Any, prefix: str = "") -> None:
    """Refuse, in one line naming the key, a value outside its dataclass's ``limits``; nested
    config dataclasses are checked too, and a dataclass's own ``check()`` (known kinds, keys that
    constrain each other) runs after its ranges."""
    limits: dict[str, Interval] = getattr(type(config), "limits", {})
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value):
            check_values(value, f"{prefix}{field.name}.")
        elif field.name in limits and value is not None and not limits[field.name].holds(value):
            raise VomError(f"{prefix}{field.name} must be {limits[field.name]}, got {value!r}")
    check = getattr(config, "check", None)
    if callable(check):
        try:
            check()
        except VomError as err:
            raise VomError(f"{prefix}{err}") from None


def _override_layer(override: str) -> Any:
    try:
        return OmegaConf.from_dotlist([override])
    except (OmegaConfBaseException, ValueError, yaml.YAMLError) as err:  # the value is YAML: `{a: [1` does not parse
        raise VomError(f"bad override {override!r}: {_keyed_first_line(err)}") from None


#: the largest recipe read: a YAML file far beyond any recipe is refused before parsing (a 50 MB one
#: would take seconds and gigabytes to expand)
RECIPE_LIMIT = 1_000_000


def _recipe_layers(path: Path, seen: tuple[Path, ...] = ()) -> list[Any]:
    """A recipe and the recipes it builds on: ``base: other.yaml`` (relative to the recipe) first."""
    if not path.is_file():
        raise VomError(f"recipe not found: {path}")
    if path.resolve() in seen:
        raise VomError(f"recipe {path} builds on itself through 'base'")
    if path.stat().st_size > RECIPE_LIMIT:
        raise VomError(f"recipe {path} is {path.stat().st_size:,} bytes; a recipe is at most {RECIPE_LIMIT:,} "
                       "(is it the right file?)")
    try:
        layer = OmegaConf.load(path)
    except (OmegaConfBaseException, OSError, ValueError, yaml.YAMLError) as err:
        raise VomError(f"cannot read recipe {path}: {_keyed_first_line(err)}") from None
    if not isinstance(layer, DictConfig):
        raise VomError(f"recipe {path} is not a mapping of keys to values (it holds a {type(layer).__name__})")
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
            raise VomError(f"imports: cannot import {name!r}: {_keyed_first_line(err)}") from None


def _keyed_first_line(err: Exception) -> str:
    """The first line of an error, led by the key it concerns where OmegaConf names one."""
    line = first_line(err)
    key = getattr(err, "full_key", None)
    return f"{key}: {line}" if key and not line.startswith(str(key)) else line

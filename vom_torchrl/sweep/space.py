"""The search space of a sweep: one entry per dimension, each a list of values, a choice among
named groups of keys, or (Optuna only) a numeric range.

.. code-block:: yaml

    space:
      train.lr_actor: [1.0e-4, 1.0e-3]          # values of one key
      update_frequency:                         # named choices, each setting several keys
        "50": {train.frames_per_batch: 2500, train.updates_per_batch: 50}
        "100": {train.frames_per_batch: 5000, train.updates_per_batch: 50}
      train.tau: {low: 1.0e-3, high: 1.0e-2, log: true}   # a range (method: optuna)

A trial is an assignment ``dimension -> label`` (a value, a choice's name, or a number drawn from
a range); :meth:`Space.overrides` turns it into the ``key=value`` overrides of its pipeline.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from vom_torchrl.errors import VomError

Label = bool | int | float | str


@dataclass(frozen=True)
class Dimension:
    name: str
    labels: tuple[Label, ...] = ()  # the grid's points; empty for a range
    groups: dict[str, dict[str, Any]] | None = None  # named choices: label -> {key: value}
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    json_labels: bool = False  # values that are not scalars (a list of arms) are labelled by their JSON

    @property
    def is_range(self) -> bool:
        return self.low is not None

    @property
    def ends(self) -> tuple[float, float]:
        """A range's low and high."""
        assert self.low is not None and self.high is not None, f"{self.name} is not a range"
        return self.low, self.high

    def keys(self, label: Label) -> dict[str, Any]:
        """The pipeline keys this dimension sets at ``label``."""
        if self.groups is not None:
            return self.groups[str(label)]
        return {self.name: json.loads(str(label)) if self.json_labels else label}


def _dimension(name: str, spec: Any) -> Dimension:
    if isinstance(spec, list):
        if not spec:
            raise VomError(f"space.{name} lists no values")
        scalar = all(isinstance(v, (bool, int, float, str)) for v in spec)
        labels = tuple(spec) if scalar else tuple(json.dumps(v) for v in spec)
        return Dimension(name, labels, json_labels=not scalar)
    if isinstance(spec, dict) and {"low", "high"} <= set(spec):
        extra = set(spec) - {"low", "high", "log", "step"}
        if extra:
            raise VomError(f"space.{name}: a range takes low, high, log and step, not {', '.join(sorted(extra))}")
        low, high = spec["low"], spec["high"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (low, high)) or low >= high:
            raise VomError(f"space.{name}: a range needs numbers low < high, got {low!r} and {high!r}")
        if spec.get("log") and low <= 0:
            raise VomError(f"space.{name}: a log range needs low > 0, got {low!r}")
        return Dimension(name, low=low, high=high, log=bool(spec.get("log", False)), step=spec.get("step"))
    if isinstance(spec, dict) and spec and all(isinstance(v, dict) for v in spec.values()):
        return Dimension(name, tuple(str(k) for k in spec), groups={str(k): dict(v) for k, v in spec.items()})
    raise VomError(f"space.{name} must be a list of values, a mapping of named choices to keys, or "
                   f"{{low, high}}, got {spec!r}")


class Space:
    """The dimensions of a sweep, in the order the sweep file lists them."""

    def __init__(self, spec: dict[str, Any]) -> None:
        if not spec:
            raise VomError("the sweep's space is empty: name at least one key to vary")
        self.dimensions = [_dimension(str(name), value) for name, value in spec.items()]

    @property
    def names(self) -> list[str]:
        return [d.name for d in self.dimensions]

    def grid(self) -> Iterator[dict[str, Label]]:
        """Every point of the Cartesian product, the last dimension varying fastest."""
        ranges = [d.name for d in self.dimensions if d.is_range]
        if ranges:
            raise VomError(f"a grid needs listed values; {', '.join(ranges)} is a range (use method: optuna)")
        for labels in itertools.product(*(d.labels for d in self.dimensions)):
            yield dict(zip(self.names, labels))

    def probes(self) -> Iterator[dict[str, Label]]:
        """Assignments that between them give every listed value, and each range's two ends, with
        the other dimensions at their first: what a sweep checks before it writes anything."""
        first = {d.name: d.labels[0] if not d.is_range else d.ends[0] for d in self.dimensions}
        for d in self.dimensions:
            for value in (d.labels if not d.is_range else d.ends):
                yield {**first, d.name: value}

    def assignment_of(self, row: dict[str, Any]) -> dict[str, Label]:
        """A ``trials.csv`` row's point, its text cells back as the space's own labels and numbers (a
        row of this call holds the values themselves: both are compared as text). Optuna is told
        the finished trials' params with it, so they match its distributions' choices."""
        point: dict[str, Label] = {}
        for d in self.dimensions:
            text = str(row[d.name])
            if d.is_range:
                point[d.name] = int(text) if isinstance(d.low, int) and isinstance(d.high, int) and not d.log \
                    else float(text)
                continue
            match = [label for label in d.labels if str(label) == text]
            if not match:
                raise VomError(f"trials.csv holds {d.name}={text!r}, which is not among the sweep's values "
                               f"{list(d.labels)}: the sweep's space changed, or the file is damaged")
            point[d.name] = match[0]
        return point

    def size(self) -> int:
        size = 1
        for d in self.dimensions:
            size *= len(d.labels) if not d.is_range else 0
        return size

    def overrides(self, assignment: dict[str, Label]) -> list[str]:
        """The pipeline's ``key=value`` overrides for one trial (values as JSON, which YAML reads)."""
        keys: dict[str, Any] = {}
        for d in self.dimensions:
            keys.update(d.keys(assignment[d.name]))
        return [f"{k}={json.dumps(v)}" for k, v in keys.items()]

    def optuna_distributions(self) -> dict[str, Any]:
        import optuna.distributions as od

        out: dict[str, Any] = {}
        for d in self.dimensions:
            if not d.is_range:
                out[d.name] = od.CategoricalDistribution(list(d.labels))
            elif isinstance(d.low, int) and isinstance(d.high, int) and not d.log:
                out[d.name] = od.IntDistribution(d.low, d.high, step=int(d.step or 1))
            else:
                out[d.name] = od.FloatDistribution(float(d.ends[0]), float(d.ends[1]), log=d.log, step=d.step)
        return out


def trial_id(assignment: dict[str, Label]) -> str:
    """A trial's folder name: the same assignment names the same folder, so a trial a killed sweep
    left half-done resumes from its checkpoints."""
    return hashlib.sha256(json.dumps(assignment, sort_keys=True).encode()).hexdigest()[:10]

"""The sweep-engine interface: what every engine is given, and the pending trials it may read."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path

from vom_torchrl.pipeline.config import PipelineConfig
from vom_torchrl.registry import Registry
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.records import is_finished, write_rows
from vom_torchrl.sweep.space import Label, Space, trial_id


class SweepEngine(ABC):
    """Runs the trials a sweep still lacks. ``rows`` (trial id -> row) holds the finished ones
    when it starts; an engine adds each trial's row as it learns of it and keeps ``trials.csv``
    written."""

    def __init__(self, config: SweepConfig, space: Space, base: PipelineConfig) -> None:
        self.config, self.space, self.base = config, space, base
        self.out = Path(config.out)

    def check(self) -> None:
        """Refuse, in one line and before the sweep folder is written, what this engine cannot run
        (a missing extra, a resource request the machine lacks, an unwritable journal)."""

    @abstractmethod
    def run(self, rows: dict[str, dict]) -> None:
        """Every trial the sweep still lacks."""

    def pending_grid(self, rows: dict[str, dict]) -> Iterator[tuple[int, dict[str, Label]]]:
        """The grid's points (the first ``trials``) without a finished row, in order."""
        finished = {r["id"] for r in rows.values() if is_finished(r)}
        for number, assignment in enumerate(self.space.grid()):
            if self.config.trials is not None and number >= self.config.trials:
                return
            if trial_id(assignment) not in finished:
                yield number, assignment

    def write(self, rows: dict[str, dict]) -> None:
        write_rows(self.out / "trials.csv", rows, self.space.names)


#: executor name -> the engine a sweep on it uses (others: ``batched``)
SWEEP_ENGINES: Registry[type[SweepEngine]] = Registry("sweep engine")


def sweep_engine(config: SweepConfig, space: Space, base: PipelineConfig) -> SweepEngine:
    """The engine for the pipeline's executor, checked."""
    cls = SWEEP_ENGINES.get(base.executor) or SWEEP_ENGINES["batched"]
    engine = cls(config, space, base)
    engine.check()
    return engine

"""The schema of a sweep file (``recipes/sweep_*.yaml`` comment each key)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

from vom_torchrl.config import COUNT, SEED, Interval, load_config
from vom_torchrl.errors import VomError


@dataclass
class SweepConfig:
    """Every key ``vom sweep`` reads."""

    # what every trial runs: ``vom run`` with this recipe (relative to the sweep file) and overrides,
    # on the executor they name (executor, ray_address, slurm.*, jobs)
    recipe: str | None = None
    overrides: list[str] = field(default_factory=list)
    out: str = "runs/sweep"
    method: str = "grid"  # grid: every point of the space, in order; optuna: a TPE study
    trials: int | None = None  # grid: the first N points (None: all); optuna: the study's size
    parallel_trials: int = 4  # trials whose jobs run side by side, on the executor's workers
    sampler_seed: int = 0  # optuna's TPE sampler
    # the objective: the final greedy return of this arm (None: each trial's first arm, so that a
    # sweep may vary `arms`), mean over the trial's seeds
    objective_arm: str | None = None
    direction: str = "maximize"
    # trials with the same dataset and embedding-network settings share those of the first of them
    share_stages: bool = True
    space: dict[str, Any] = field(default_factory=dict)

    limits: ClassVar[dict[str, Interval]] = {"trials": COUNT, "parallel_trials": COUNT,
                                            "sampler_seed": SEED}

    def check(self) -> None:
        if self.method not in ("grid", "optuna"):
            raise VomError(f"method must be grid or optuna, got {self.method!r}")
        if self.direction not in ("maximize", "minimize"):
            raise VomError(f"direction must be maximize or minimize, got {self.direction!r}")
        if self.method == "optuna" and self.trials is None:
            raise VomError("method optuna needs trials: the study's size")


def sweep_config(path: str | Path, overrides: list[str] | None = None) -> SweepConfig:
    """The sweep file with ``key=value`` overrides: a key of the sweep (``out=``, ``trials=``)
    changes the sweep, any other (``executor=ray``, ``train.total_frames=...``) is added to the
    pipeline overrides every trial sets. The ``recipe`` is read relative to the file's folder."""
    own = {f.name for f in fields(SweepConfig)}
    mine = [o for o in overrides or [] if o.split("=", 1)[0].split(".", 1)[0] in own]
    theirs = [o for o in overrides or [] if o not in mine]
    config = load_config(SweepConfig(), path, mine)
    config.overrides = [*config.overrides, *theirs]
    if config.recipe is not None and not Path(config.recipe).is_absolute():
        config.recipe = str(Path(path).parent / config.recipe)
    return config

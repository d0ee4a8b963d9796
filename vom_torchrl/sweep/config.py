"""The schema of a sweep file (``recipes/sweep_*.yaml`` comment each key)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

from vom_torchrl.config import COUNT, SEED, Interval, load_config
from vom_torchrl.errors import VomError


SCHEDULERS = ("none", "asha", "median")


@dataclass
class TrialResources:
    """``executor: ray``: what Ray Tune reserves for one trial; its pipeline runs ``cpu`` jobs side
    by side."""

    cpu: int = 1
    gpu: float = 0.0  # a fraction shares one GPU between trials

    limits: ClassVar[dict[str, Interval]] = {"cpu": COUNT, "gpu": Interval(0.0, None)}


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
    # local: the trials of a batch, their jobs one graph; ray: the trials Tune runs at once; slurm runs
    # jobs (or slurm.array_parallelism) at once instead
    parallel_trials: int = 4
    sampler_seed: int = 0  # optuna's TPE sampler
    # the objective: the final greedy return of this arm (None: each trial's first arm, so that a
    # sweep may vary `arms`), mean over the trial's seeds
    objective_arm: str | None = None
    direction: str = "maximize"
    # trials with the same dataset and embedding-network settings share those of the first of them
    share_stages: bool = True
    space: dict[str, Any] = field(default_factory=dict)
    # executor ray (Ray Tune): stopping hopeless trials early, on the objective arm's evaluations
    scheduler: str = "none"  # none | asha (successive halving) | median (stop below the median)
    grace_period: int = 2  # evaluations every trial makes before a scheduler may stop it
    reduction_factor: int = 3  # asha: one trial in this many goes on at each rung
    resources_per_trial: TrialResources = field(default_factory=TrialResources)
    # ray: times a failed trial is retried; slurm: times a timed-out task is requeued (a preempted
    # one always is); either resumes from the trial's last checkpoint
    max_failures: int = 0
    # executor slurm with method optuna: the study's journal (optuna's JournalStorage), shared by its
    # workers and by any other driver given the same file; None: OUT/optuna.journal
    journal: str | None = None

    limits: ClassVar[dict[str, Interval]] = {"trials": COUNT, "parallel_trials": COUNT,
                                            "sampler_seed": SEED, "grace_period": COUNT,
                                            "reduction_factor": Interval(2, None),
                                            "max_failures": Interval(0, None)}

    def check(self) -> None:
        if self.method not in ("grid", "optuna"):
            raise VomError(f"method must be grid or optuna, got {self.method!r}")
        if self.direction not in ("maximize", "minimize"):
            raise VomError(f"direction must be maximize or minimize, got {self.direction!r}")
        if self.method == "optuna" and self.trials is None:
            raise VomError("method optuna needs trials: the study's size")
        if self.scheduler not in SCHEDULERS:
            raise VomError(f"scheduler must be one of {', '.join(SCHEDULERS)}, got {self.scheduler!r}")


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

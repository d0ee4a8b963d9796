"""Every key ``vom cross-play`` reads; the best responses' schedule is the quick default's."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from vom_torchrl.config import COUNT, RECIPES, Interval, load_config
from vom_torchrl.errors import VomError
from vom_torchrl.pipeline.config import PipelineConfig, pipeline_config
from vom_torchrl.pipeline.executors import EXECUTORS
from vom_torchrl.pipeline.executors.base import SlurmSettings
from vom_torchrl.training.config import TrainConfig


@dataclass
class CrossPlayConfig:
    """A best response per member (NOM's learner against that member alone), every best response
    played against every member, and one NOM agent trained against the whole pool beside them."""

    imports: list[str] = field(default_factory=list)
    task: str = "speaker_listener"
    pool: str = "scripted"  # a shipped pool name or a manifest path
    members: list[int] | None = None  # the members to train best responses to; None: all
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])  # per best response
    episodes: int = 100  # greedy episodes per (best response, member) cell
    out: str | None = None  # default runs/cross_play/TASK-POOL
    # where the jobs run: the keys of vom run, with its defaults
    jobs: int = PipelineConfig.jobs
    progress: bool = PipelineConfig.progress
    executor: str = PipelineConfig.executor
    ray_address: str | None = PipelineConfig.ray_address
    slurm: SlurmSettings = field(default_factory=SlurmSettings)
    # the best responses' TrainConfig (variant nom; task, pool and seed are set per job)
    train: TrainConfig = field(default_factory=TrainConfig)

    limits: ClassVar[dict[str, Interval]] = {**dict.fromkeys(("episodes", "jobs"), COUNT)}

    def check(self) -> None:
        if self.executor not in EXECUTORS:
            raise VomError(f"unknown executor {self.executor!r}; known executors: {', '.join(EXECUTORS)}")
        if not self.seeds:
            raise VomError("vom cross-play needs at least one seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise VomError(f"seeds lists a seed more than once: {list(self.seeds)}")
        if self.members is not None and len(set(self.members)) != len(self.members):
            raise VomError(f"members lists a member more than once: {list(self.members)}")


#: the command's own defaults over the quick default's training schedule
CROSS_PLAY_DEFAULT = RECIPES / "cross_play.yaml"


def cross_play_config(recipe: str | Path | None = None, overrides: list[str] | None = None) -> CrossPlayConfig:
    """The quick default's ``train`` (one source for the schedule), this command's recipe, the
    user's recipe, then the overrides."""
    return load_config(CrossPlayConfig(train=pipeline_config().train), [CROSS_PLAY_DEFAULT, recipe], overrides)

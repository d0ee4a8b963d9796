"""The schema of the main job, ``vom run TASK``: one config for every stage of the pipeline.

The embedded default is the README's quick start: speaker-listener against the three cyclic-code
speakers (``cyclic3``), small networks and a data-rich schedule (many frames, few updates), so that
the whole pipeline (dataset, VAE, random / NOM / TOM / inference over three seeds, evaluation,
report) finishes in under 10 minutes on 2 cores. ``recipes/run_quick.yaml`` holds what it changes
from :class:`PipelineConfig`'s defaults; ``recipes/run_results.yaml`` plays the five-member pools
with Grover's baseline added; ``recipes/arms.yaml`` defines the shipped arms.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import yaml

from vom_torchrl.config import COUNT, FRACTION, NON_NEGATIVE, PROBABILITY, RECIPES, Interval, load_config
from vom_torchrl.errors import VomError
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.pipeline.executors import EXECUTORS, SlurmSettings
from vom_torchrl.registry import Registry
from vom_torchrl.training.config import TrainConfig

#: the quick start's pool per task; a smaller problem than the five-member pool, see ``vom pools``
QUICK_POOLS = {"speaker_listener": "cyclic3"}

#: the shipped arms: name -> the TrainConfig keys it changes (``variant`` is the one line that swaps
#: the wiring)
ARMS_FILE = RECIPES / "arms.yaml"


def _shipped_arms() -> Registry[dict[str, Any]]:
    """The arms of ``recipes/arms.yaml``, by name: TrainConfig keys over the pipeline's ``train``."""
    arms: Registry[dict[str, Any]] = Registry("arm")
    for name, keys in yaml.safe_load(ARMS_FILE.read_text()).items():
        arms.register(name)(keys)
    return arms


ARMS = _shipped_arms()


@dataclass
class PipelineConfig:
    """Every key ``vom run`` reads, with its default and its comment (``recipes/run_quick.yaml``, the
    embedded default, changes some of them)."""

    imports: list[str] = field(default_factory=list)  # user modules that register variants or learners
    task: str = "speaker_listener"
    pool: str | None = None  # a pool name or manifest path; None: QUICK_POOLS, else the task's scripted pool
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    out: str | None = None  # the run folder; default runs/TASK
    jobs: int = 2  # jobs side by side, one process and one thread each (ray: the cluster's CPUs decide)
    progress: bool = True
    # where the jobs run (docs/scale-out.md): local (worker processes here), ray or slurm
    executor: str = "local"
    ray_address: str | None = None  # executor ray: None starts one here, auto, or ray://host:port
    slurm: SlurmSettings = field(default_factory=SlurmSettings)  # executor slurm (submitit)
    # stage 1: the opponents' trajectories, played against the task's reference learner
    dataset_episodes: int = 100  # per pool member
    held_out_fraction: float = 0.2  # the last episodes of each member: IICR and PCA read these only
    # stage 2: the embedding networks (the kind is chosen per arm: vae for tom/inference, grover)
    opponent_model: OpponentModelConfig = field(default_factory=OpponentModelConfig)
    # true: every learner seed s trains against its own embedding networks, trained with seed s
    # (table 5.3 over several VAE seeds); false: one model per kind, opponent_model.seed, for all
    opponent_model_per_seed: bool = False
    # stage 3: every arm is trained with every seed from ``train`` updated by the arm's keys
    # (``train.task``, ``train.pool`` and ``train.seed`` are set by the keys above)
    train: TrainConfig = field(default_factory=TrainConfig)
    arms: list[str] = field(default_factory=lambda: ["random", "nom", "tom", "inference"])  # + grover, ablations
    define_arms: dict[str, Any] = field(default_factory=dict)  # new arms, or changes to those of ARMS
    # stage 4: opponent identification (table 5.4) with each inference agent
    identification_episodes: int = 1_000
    # and table 5.3 as the thesis measured it: the opponents' trajectories against this arm's
    # trained agents (each seed's, with its embedding network); no such arm: the column is left out
    iicr_arm: str = "tom"
    iicr_episodes: int = 500  # spread evenly over the pool
    # stage 5: every trained arm played greedily against other pools of the task (``vom eval``),
    # one report table each: shipped names, manifest paths, NAME:0,2 selections
    eval_pools: list[str] = field(default_factory=list)
    eval_pool_episodes: int = 100  # greedy episodes per member of each
    # and against the pool it trained on with the playing member redrawn at every step with each
    # of these probabilities (switching opponents; `vom eval switch_prob=P`), one table each
    eval_switch_probs: list[float] = field(default_factory=list)
    # leave one out: train (dataset and embedding networks included) on every member of ``pool`` but
    # this one, and play it as an extra eval pool; None trains on them all
    holdout: int | None = None

    limits: ClassVar[dict[str, Interval]] = {
        **dict.fromkeys(("jobs", "dataset_episodes", "identification_episodes", "iicr_episodes",
                         "eval_pool_episodes"), COUNT),
        "holdout": NON_NEGATIVE,
        "held_out_fraction": FRACTION,
    }

    def check(self) -> None:
        bad = [p for p in self.eval_switch_probs if not PROBABILITY.holds(p)]
        if bad:
            raise VomError(f"eval_switch_probs must each be {PROBABILITY}, got {', '.join(map(str, bad))}")
        if self.executor not in EXECUTORS:
            raise VomError(f"unknown executor {self.executor!r}; known executors: {', '.join(EXECUTORS)}")

    def pool_name(self) -> str:
        """``pool``, or the task's default: the pool before any ``holdout``."""
        return self.pool or QUICK_POOLS.get(self.task, "scripted")

    def split(self, members: int) -> tuple[str, list[str]]:
        """The pool the arms train against and the pools they are played against after training,
        for a ``pool_name()`` of ``members`` members: with ``holdout`` K, every member but K, and K
        alone after ``eval_pools``."""
        name = self.pool_name()
        if self.holdout is None:
            return name, list(self.eval_pools)
        if ":" in name:
            raise VomError(f"holdout leaves one member of a whole pool out; pool {name!r} is already a selection")
        if self.holdout >= members:
            raise VomError(f"holdout must name a member of pool {name!r} (0 to {members - 1}), got {self.holdout}")
        kept = ",".join(str(m) for m in range(members) if m != self.holdout)
        return f"{name}:{kept}", [*self.eval_pools, f"{name}:{self.holdout}"]

    def switching(self, trained_pool: str) -> dict[str, tuple[str, float]]:
        """Stage 5's switching games: their label -> (the pool trained on, the switch probability)."""
        return {f"{trained_pool} switch_prob={p}": (trained_pool, p) for p in self.eval_switch_probs}


#: the main job's embedded default, the README's quick start: what it changes of PipelineConfig's defaults
QUICK_DEFAULT = RECIPES / "run_quick.yaml"


def pipeline_config(recipe: str | Path | None = None, overrides: list[str] | None = None) -> PipelineConfig:
    """What ``vom run`` runs: the embedded default, then the user's recipe, then the overrides."""
    return load_config(PipelineConfig(), [QUICK_DEFAULT, recipe], overrides)

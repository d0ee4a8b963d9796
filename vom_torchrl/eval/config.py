"""Every key ``vom eval`` reads; unset ones take the run's own values."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from vom_torchrl.config import COUNT, PROBABILITY, SEED, Interval


@dataclass
class EvalConfig:
    """What to play a trained run against, and how much of it."""

    imports: list[str] = field(default_factory=list)  # user modules that register the run's variant or learner
    run_dir: str = ""  # a `vom train` run folder, or a `vom run` arm folder (RUN/arms/ARM-sS)
    pool: str | None = None  # a shipped pool name, a manifest path, NAME:0,2; None: the run's own pool
    episodes: int = 100  # greedy episodes per member
    seed: int | None = None  # None: the run's seed
    backend: str | None = None  # None: the run's backend
    switch_prob: float = 0.0  # each episode's member redrawn at every step with this probability
    out: str | None = None  # default RUN_DIR/eval.json

    limits: ClassVar[dict[str, Interval]] = {"episodes": COUNT, "seed": SEED, "switch_prob": PROBABILITY}

"""The opponent-model stage's settings (``opponent_model:`` in a pipeline recipe)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vom_torchrl.config import COUNT, NON_NEGATIVE, POSITIVE, SEED, Interval
from vom_torchrl.errors import VomError
from vom_torchrl.modules.opponent_model import EMBEDDING_DIM, EMBEDDING_WIDTH
from vom_torchrl.objectives.triplet import LAMBDA
from vom_torchrl.objectives.vae import BETA
from vom_torchrl.opponent_models.kinds import get_opponent_model


@dataclass
class OpponentModelConfig:
    kind: str = "vae"
    steps: int = 2_000
    rounds_per_batch: int = 1  # algorithm 1 rounds: M * (M - 1) triplets each
    lr: float = 1e-3
    beta: float = BETA
    lam: float = LAMBDA
    z_dim: int = EMBEDDING_DIM
    width: int = EMBEDDING_WIDTH
    seed: int = 0
    log_every: int = 100

    limits: ClassVar[dict[str, Interval]] = {
        **dict.fromkeys(("steps", "rounds_per_batch", "z_dim", "width", "log_every"), COUNT),
        **dict.fromkeys(("beta", "lam"), NON_NEGATIVE), "seed": SEED,
        "lr": POSITIVE,
    }

    def check(self) -> None:
        try:
            get_opponent_model(self.kind)
        except VomError as err:
            raise VomError(f"kind: {err}") from None

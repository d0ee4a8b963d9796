"""The opponent-model stage: train an embedding network on a dataset of opponent episodes.

``kind`` is the one line that swaps the model, a name in the registry of
:mod:`vom_torchrl.training.opponent_model_kinds`: ``vae`` (thesis: Gaussian embedding,
reconstruction + beta * KL + lambda * triplet), ``grover`` (point embedding, imitation + lambda *
triplet) or one added with ``register_opponent_model``. Progress is measured by the IICR (eq. 5.3)
of last-step embeddings on held-out episodes.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import torch
from safetensors.torch import save_file
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from tqdm import tqdm

from vom_torchrl.config import COUNT, NON_NEGATIVE, POSITIVE, SEED, Interval
from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.evaluation.metrics import iicr
from vom_torchrl.io import atomic_write, atomic_write_text, read_manifest_and_tensors, require_fields
from vom_torchrl.modules.opponent_model import EMBEDDING_DIM, EMBEDDING_WIDTH
from vom_torchrl.objectives.triplet import LAMBDA
from vom_torchrl.objectives.vae import BETA
from vom_torchrl.tasks import get_task
from vom_torchrl.training.opponent_model_kinds import get_opponent_model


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


@dataclass
class OpponentModel:
    encoder: TensorDictModuleBase
    kind: str
    history: list[dict[str, float]]


def embed_last_step(encoder: TensorDictModuleBase, episodes: TensorDictBase, kind: str) -> torch.Tensor:
    """Each episode's embedding at its last step, the kind's ``embedding_key`` (the VAE's mean,
    Grover's point), computed deterministically."""
    key = get_opponent_model(kind).embedding_key
    with torch.no_grad(), set_recurrent_mode(True), set_exploration_type(ExplorationType.DETERMINISTIC):
        return encoder(episodes.copy()).get(key)[:, -1]


def loss_terms(losses: Sequence[nn.Module], triplets: TensorDictBase) -> TensorDictBase:
    """Every loss's outputs on one batch of triplets, in order; two losses writing one name are
    refused, as one of the two would silently go untrained."""
    out = TensorDict({}, batch_size=[])
    for loss in losses:
        terms = loss(triplets)
        if clash := sorted(set(out.keys()) & set(terms.keys())):
            raise VomError(f"two losses of the opponent model write {', '.join(clash)}")
        out.update(terms)
    return out


def train_opponent_model(dataset: OpponentDataset, config: OpponentModelConfig,
                         progress: bool = False) -> OpponentModel:
    """Adam on the sum of the kind's ``loss_*`` terms over algorithm 1's triplet batches, the
    held-out IICR logged every ``log_every`` steps."""
    kind = get_opponent_model(config.kind)
    spec = get_task(dataset.task)
    torch.manual_seed(config.seed)
    encoder = kind.encoder(spec, config)
    losses = nn.ModuleList(kind.losses(spec, config, encoder))
    optimiser = torch.optim.Adam(losses.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(config.seed)
    _, held_out = dataset.split()
    labels = held_out["opponent_id"][:, 0, 0]
    history = [{"step": 0,
                "opponent_model/iicr_held_out": iicr(embed_last_step(encoder, held_out, config.kind), labels)}]
    for step in tqdm(range(1, config.steps + 1), desc=f"opponent model ({config.kind})", disable=not progress):
        out = loss_terms(losses, dataset.triplets(config.rounds_per_batch, generator))
        terms = [v for k, v in out.items() if k.startswith("loss_")]
        if not terms:
            raise VomError(f"opponent model kind {config.kind!r} has no loss_* terms to train: {', '.join(out.keys())}")
        loss = sum(terms)
        if not torch.isfinite(loss):
            raise VomError(f"non-finite opponent-model loss at step {step}")
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if step % config.log_every == 0 or step == config.steps:
            record = {f"opponent_model/{k}": v.item() for k, v in out.items()}
            record["opponent_model/iicr_held_out"] = iicr(embed_last_step(encoder, held_out, config.kind), labels)
            history.append({"step": step, **record})
    return OpponentModel(encoder, config.kind, history)


# --------------------------------------------------------------------------------------- storage
MODEL_FORMAT = "vom-torchrl/opponent-model"


def save_opponent_model(path: str | Path, model: OpponentModel, dataset: OpponentDataset,
                        config: OpponentModelConfig, made_with: dict[str, Any] | None = None) -> Path:
    """``NAME.safetensors`` (the encoder's weights) and ``NAME.json`` (what it is, what it fits,
    and ``made_with``: the settings its maker names, for a caller that reuses the file)."""
    path = Path(path).with_suffix(".safetensors")
    weights = {k: v.contiguous() for k, v in model.encoder.state_dict().items()}
    atomic_write(path, lambda p: save_file(weights, str(p)))
    manifest = {
        "format": MODEL_FORMAT, "kind": model.kind, "task": dataset.task, "pool": dataset.pool,
        "pool_size": dataset.pool_size, "z_dim": config.z_dim, "width": config.width,
        "iicr_held_out": model.history[-1]["opponent_model/iicr_held_out"],
        **({"made_with": made_with} if made_with else {}),
    }
    atomic_write_text(path.with_suffix(".json"), json.dumps(manifest, indent=2) + "\n")
    return path


def load_opponent_model(path: str | Path, task: str, pool: str) -> tuple[TensorDictModuleBase, dict[str, Any]]:
    """The trained encoder and its manifest; refuses a model of another task or pool."""
    path = Path(path).with_suffix(".safetensors")
    manifest, weights = read_manifest_and_tensors(path.with_suffix(".json"), path, "opponent model")
    if manifest.get("format") != MODEL_FORMAT:
        raise VomError(f"{path.with_suffix('.json')} is not an opponent model manifest")
    require_fields(manifest, {"kind": str, "task": str, "pool": str, "z_dim": (int, 1, 4096),
                              "width": (int, 1, 65_536), "iicr_held_out": float}, "opponent model",
                   path.with_suffix(".json"))
    if manifest["task"] != get_task(task).name or manifest["pool"] != pool:
        raise VomError(f"opponent model {path} was trained on {manifest['task']} against pool "
                       f"{manifest['pool']!r}, not {get_task(task).name} against {pool!r}")
    recorded = OpponentModelConfig(kind=manifest["kind"], z_dim=manifest["z_dim"], width=manifest["width"])
    encoder = get_opponent_model(recorded.kind).encoder(get_task(task), recorded)
    try:
        encoder.load_state_dict(weights)
    except RuntimeError as err:
        raise VomError(f"opponent model {path} does not match its manifest: {first_line(err)}") from None
    return encoder, manifest

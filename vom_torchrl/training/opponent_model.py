"""The opponent-model stage: train the VAE + triplet model (or Grover et al.'s) on a dataset.

``kind`` is the one line that swaps the model: ``vae`` (thesis: Gaussian embedding, reconstruction +
beta * KL + lambda * triplet) or ``grover`` (point embedding, imitation + lambda * triplet).
Progress is measured by the IICR (eq. 5.3) of last-step embeddings on held-out episodes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from tqdm import tqdm

from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.metrics import iicr
from vom_torchrl.io import atomic_write, atomic_write_text, read_manifest_and_tensors
from vom_torchrl.modules.opponent_model import (
    EMBEDDING_DIM, EMBEDDING_WIDTH, ActionDecoder, ObservationDecoder, make_opponent_encoder,
)
from vom_torchrl.objectives.grover import GroverLoss
from vom_torchrl.objectives.triplet import LAMBDA, TripletLoss
from vom_torchrl.objectives.vae import BETA, VAELoss
from vom_torchrl.tasks import get_task

KINDS = ("vae", "grover")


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


@dataclass
class OpponentModel:
    encoder: TensorDictModuleBase
    kind: str
    history: list[dict[str, float]]


def embed_last_step(encoder: TensorDictModuleBase, episodes, kind: str) -> torch.Tensor:
    """Each episode's embedding at its last step: the mean for the VAE, the point for Grover."""
    key = ("embedding", "loc") if kind == "vae" else ("embedding", "z")
    with torch.no_grad(), set_recurrent_mode(True), set_exploration_type(ExplorationType.DETERMINISTIC):
        return encoder(episodes.copy()).get(key)[:, -1]


def train_opponent_model(dataset: OpponentDataset, config: OpponentModelConfig, progress: bool = False) -> OpponentModel:
    if config.kind not in KINDS:
        raise VomError(f"unknown opponent model kind {config.kind!r}; known kinds: {', '.join(KINDS)}")
    spec = get_task(dataset.task)
    torch.manual_seed(config.seed)
    encoder = make_opponent_encoder(spec, config.z_dim, config.width, point=config.kind == "grover")
    heads = spec.opponent_action_heads
    action_decoder = ActionDecoder(spec, config.z_dim, config.width)
    if config.kind == "vae":
        vae = VAELoss(encoder, ObservationDecoder(spec, config.z_dim, config.width), action_decoder, heads, config.beta)
        triplet = TripletLoss(encoder, config.lam)
        modules = [vae]
    else:
        grover = GroverLoss(encoder, action_decoder, heads, config.lam)
        modules = [grover]
    params = [p for m in modules for p in m.parameters()]
    optimiser = torch.optim.Adam(params, lr=config.lr)
    generator = torch.Generator().manual_seed(config.seed)
    _, held_out = dataset.split()
    labels = held_out["opponent_id"][:, 0, 0]
    history = [{"step": 0, "opponent_model/iicr_held_out": iicr(embed_last_step(encoder, held_out, config.kind), labels)}]
    for step in tqdm(range(1, config.steps + 1), desc=f"opponent model ({config.kind})", disable=not progress):
        batch = dataset.triplets(config.rounds_per_batch, generator)
        if config.kind == "vae":
            out = vae(batch[:, 0]).update(triplet(batch))
            loss = out["loss_reconstruction"] + out["loss_kl"] + out["loss_triplet"]
        else:
            out = grover(batch)
            loss = out["loss_imitation"] + out["loss_triplet"]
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
                        config: OpponentModelConfig) -> Path:
    """``NAME.safetensors`` (the encoder's weights) and ``NAME.json`` (what it is, what it fits)."""
    path = Path(path).with_suffix(".safetensors")
    weights = {k: v.contiguous() for k, v in model.encoder.state_dict().items()}
    atomic_write(path, lambda p: save_file(weights, str(p)))
    manifest = {
        "format": MODEL_FORMAT, "kind": model.kind, "task": dataset.task, "pool": dataset.pool,
        "pool_size": dataset.pool_size, "z_dim": config.z_dim, "width": config.width,
        "iicr_held_out": model.history[-1]["opponent_model/iicr_held_out"],
    }
    atomic_write_text(path.with_suffix(".json"), json.dumps(manifest, indent=2) + "\n")
    return path


def load_opponent_model(path: str | Path, task: str, pool: str) -> tuple[TensorDictModuleBase, dict[str, Any]]:
    """The trained encoder and its manifest; refuses a model of another task or pool."""
    path = Path(path).with_suffix(".safetensors")
    manifest, weights = read_manifest_and_tensors(path.with_suffix(".json"), path, "opponent model")
    if manifest.get("format") != MODEL_FORMAT:
        raise VomError(f"{path.with_suffix('.json')} is not an opponent model manifest")
    if manifest["task"] != get_task(task).name or manifest["pool"] != pool:
        raise VomError(f"opponent model {path} was trained on {manifest['task']} against pool "
                       f"{manifest['pool']!r}, not {get_task(task).name} against {pool!r}")
    encoder = make_opponent_encoder(get_task(task), manifest["z_dim"], manifest["width"],
                                    point=manifest["kind"] == "grover")
    try:
        encoder.load_state_dict(weights)
    except RuntimeError as err:
        raise VomError(f"opponent model {path} does not match its manifest: {str(err).splitlines()[0]}") from None
    return encoder, manifest

"""The opponent-model stage: train an embedding network on a dataset of opponent episodes.

``kind`` is the one line that swaps the model, a name in the registry of
:mod:`vom_torchrl.opponent_models.kinds`: ``vae`` (thesis: Gaussian embedding,
reconstruction + beta * KL + lambda * triplet), ``grover`` (point embedding, imitation + lambda *
triplet) or one added with ``register_opponent_model``. Progress is measured by the IICR (eq. 5.3)
of last-step embeddings on held-out episodes.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from tqdm import tqdm

from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.metrics import iicr
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponent_models.kinds import get_opponent_model
from vom_torchrl.tasks import get_task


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


def loss_terms(losses: Iterable[nn.Module], triplets: TensorDictBase) -> TensorDictBase:
    """Every loss's outputs on one batch of triplets, in order; two losses writing one name are
    refused, as one of the two would silently go untrained."""
    out = TensorDict({}, batch_size=[])
    for loss in losses:
        terms = loss(triplets)
        if clash := sorted(set(out.keys()) & set(terms.keys())):
            raise VomError(f"two losses of the opponent model write {', '.join(map(str, clash))}")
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
        loss = cast(torch.Tensor, sum(terms))
        if not torch.isfinite(loss):
            raise VomError(f"non-finite opponent-model loss at step {step}")
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if step % config.log_every == 0 or step == config.steps:
            record = {f"opponent_model/{k}": cast(torch.Tensor, v).item() for k, v in out.items()}
            record["opponent_model/iicr_held_out"] = iicr(embed_last_step(encoder, held_out, config.kind), labels)
            history.append({"step": step, **record})
    return OpponentModel(encoder, config.kind, history)

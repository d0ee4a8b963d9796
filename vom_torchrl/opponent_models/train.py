"""The opponent-model stage: train an embedding network on a dataset of opponent episodes.

``kind`` is the one line that swaps the model, a name in the registry of
:mod:`vom_torchrl.opponent_models.kinds`: ``vae`` (thesis: Gaussian embedding,
reconstruction + beta * KL + lambda * triplet), ``grover`` (point embedding, imitation + lambda *
triplet) or one added with ``register_opponent_model``. Progress is measured by the IICR (eq. 5.3)
of last-step embeddings on held-out episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from tqdm import tqdm

from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.metrics import iicr
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponent_models.kinds import get_opponent_model
from vom_torchrl.opponent_models.learner import OpponentModelLoss, TripletBatches, opponent_model_learner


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


def train_opponent_model(dataset: OpponentDataset, config: OpponentModelConfig,
                         progress: bool = False) -> OpponentModel:
    """Adam on the sum of the kind's ``loss_*`` terms over algorithm 1's triplet batches, through the
    same :class:`~vom_torchrl.training.learner.Learner` as the policy; the held-out IICR logged every
    ``log_every`` steps."""
    kind = get_opponent_model(config.kind)
    spec = dataset.task
    torch.manual_seed(config.seed)
    encoder = kind.encoder(spec, config)
    loss = OpponentModelLoss(kind.losses(spec, config, encoder))
    generator = torch.Generator().manual_seed(config.seed)
    learner = opponent_model_learner(loss, TripletBatches(dataset, config.rounds_per_batch, generator), config.lr)
    _, held_out = dataset.split()
    labels = held_out["opponent_id"][:, 0, 0]
    history = [{"step": 0,
                "opponent_model/iicr_held_out": iicr(embed_last_step(encoder, held_out, config.kind), labels)}]
    for step in tqdm(range(1, config.steps + 1), desc=f"opponent model ({config.kind})", disable=not progress):
        out = learner.update(step - 1)
        if not all(torch.isfinite(out.get(k)) for k in loss.loss_keys):
            raise VomError(f"non-finite opponent-model loss at step {step}")
        if step % config.log_every == 0 or step == config.steps:
            record = {f"opponent_model/{k}": cast(torch.Tensor, v).item() for k, v in out.items()}
            record["opponent_model/iicr_held_out"] = iicr(embed_last_step(encoder, held_out, config.kind), labels)
            history.append({"step": step, **record})
    return OpponentModel(encoder, config.kind, history)

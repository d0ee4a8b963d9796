"""Table 5.4 from played episodes: whom does an agent's embedding say it plays against?"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from vom_torchrl.evaluation.metrics import cluster_agreement, kmeans_clusters, true_id_accuracy


@dataclass
class Identification:
    accuracy: float | None  # table 5.4: agreement with the embedding network's k-means cluster (None without one)
    true_id_accuracy: float  # the inference embedding's cluster, matched to members (Hungarian), against the id
    embeddings: torch.Tensor  # [N, z] the embedding network's, at each episode's last step
    inferred: torch.Tensor  # [N, z] the inference network's
    labels: torch.Tensor  # [N] the opponent ids


def identification_from_rollout(rollout: TensorDictBase, pool_size: int, seed: int,
                                embedding_key: NestedKey | None = ("embedding", "loc"),
                                inferred_key: NestedKey = ("inference", "loc")) -> Identification:
    """Table 5.4 from ``[episodes, T]`` rollouts: both networks' means after the *last* step of
    each episode (``("next", ...)`` at ``t = T - 1``), when the whole trajectory has been seen.

    Without an embedding network (``embedding_key`` None: a local encoder trained end to end)
    k-means is fitted on the inferred embeddings themselves; table 5.4's agreement is then not
    defined (None) and the true-id accuracy reads those clusters.

    The true member is the one playing that last step: where members switch mid-episode
    (``switch_prob``) the last-step embedding is asked to name the member it is playing now, not
    the one the episode began with; without switching the two are the same."""
    last = rollout[:, -1]["next"]
    inferred = last[inferred_key]
    embeddings = last[embedding_key] if embedding_key is not None else inferred
    labels = rollout[:, -1]["opponent_id"].flatten()
    truth, guessed = kmeans_clusters(embeddings, inferred, pool_size, seed)
    agreement = cluster_agreement(truth, guessed) if embedding_key is not None else None
    return Identification(agreement, true_id_accuracy(guessed, labels, pool_size), embeddings, inferred, labels)

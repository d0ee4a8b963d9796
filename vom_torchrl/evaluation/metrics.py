"""Embedding metrics of chapter 5, as pure functions of tensors."""

from __future__ import annotations

import math

import torch

from vom_torchrl.errors import VomError


def iicr(embeddings: torch.Tensor, labels: torch.Tensor) -> float:
    """Intra-inter clustering ratio (eq. 5.3; Grover et al. 2018); below 1 means separated.

    The numerator averages, over agents, the mean distance between all pairs of one agent's
    embeddings (``1/N_i^2`` over ordered pairs, self-pairs included, as eq. 5.3 writes it); the
    denominator averages, over ordered pairs of different agents, the mean distance between their
    embeddings.
    """
    if embeddings.ndim != 2 or labels.shape != embeddings.shape[:1]:
        raise VomError("iicr wants embeddings [N, d] and labels [N], "
                       f"got {list(embeddings.shape)} and {list(labels.shape)}")
    groups = [embeddings[labels == a] for a in labels.unique()]
    if len(groups) < 2:
        raise VomError("iicr needs embeddings of at least two agents")
    intra = torch.stack([torch.cdist(g, g).mean() for g in groups]).mean()
    inter = torch.stack([
        torch.cdist(gi, gj).mean() for i, gi in enumerate(groups) for j, gj in enumerate(groups) if i != j
    ]).mean()
    return (intra / inter).item()


def identification_accuracy(embeddings: torch.Tensor, inferred: torch.Tensor, pool_size: int, seed: int = 0) -> float:
    """Table 5.4: the share of inference embeddings that fall in the k-means cluster of the true one.

    k-means with ``k = pool_size`` is fitted on the embedding network's embeddings (one per episode);
    episode ``i`` counts when its inference embedding is assigned the cluster of its embedding. This
    is agreement with a clustering, not with the opponent's id: :func:`true_id_accuracy` is that.
    """
    return cluster_agreement(*kmeans_clusters(embeddings, inferred, pool_size, seed))


def cluster_agreement(truth: torch.Tensor, guessed: torch.Tensor) -> float:
    """The share of episodes whose two cluster assignments agree (exact: counts over a count)."""
    return int((guessed == truth).sum()) / guessed.numel()


def kmeans_clusters(embeddings: torch.Tensor, inferred: torch.Tensor, pool_size: int,
                    seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """k-means (``k = pool_size``) fitted on ``embeddings`` ``[N, d]``: the cluster of each
    embedding and the cluster each ``inferred`` embedding is assigned, both ``[N]``."""
    from sklearn.cluster import KMeans

    if embeddings.shape != inferred.shape or embeddings.ndim != 2:
        raise VomError(f"identification wants two [N, d] tensors of one shape, got {list(embeddings.shape)} "
                       f"and {list(inferred.shape)}")
    if embeddings.shape[0] < pool_size:
        raise VomError(f"k-means with k = {pool_size} needs at least {pool_size} episodes, got {embeddings.shape[0]}")
    kmeans = KMeans(n_clusters=pool_size, n_init=10, random_state=seed).fit(embeddings.double().numpy())
    return torch.from_numpy(kmeans.labels_).long(), torch.from_numpy(kmeans.predict(inferred.double().numpy())).long()


def true_id_accuracy(clusters: torch.Tensor, labels: torch.Tensor, pool_size: int) -> float:
    """The share of episodes whose cluster names their true member, once clusters are matched
    one-to-one to members by the Hungarian assignment that maximises that share.

    Examples:
        >>> true_id_accuracy(torch.tensor([2, 2, 0, 0, 1]), torch.tensor([0, 0, 1, 1, 1]), 3)
        0.8
    """
    from scipy.optimize import linear_sum_assignment

    if clusters.shape != labels.shape or clusters.ndim != 1 or clusters.numel() == 0:
        raise VomError(f"true-id accuracy wants two non-empty [N] tensors of one shape, got {list(clusters.shape)} "
                       f"and {list(labels.shape)}")
    counts = torch.zeros(pool_size, pool_size, dtype=torch.long)
    counts.index_put_((clusters.long(), labels.long()), torch.ones_like(clusters, dtype=torch.long), accumulate=True)
    rows, cols = linear_sum_assignment(counts.numpy(), maximize=True)
    return float(counts[rows, cols].sum()) / clusters.numel()


def gap(floor: tuple[float, float], ceiling: tuple[float, float]) -> tuple[float, float]:
    """``ceiling − floor`` of two (mean, 2 s.e.) pairs and two standard errors of that difference."""
    return ceiling[0] - floor[0], math.hypot(floor[1], ceiling[1])


def gap_is_open(difference: tuple[float, float]) -> bool:
    """Whether a (ceiling − floor, 2 s.e.) leaves a gap to close: more than two standard errors above
    zero. A ceiling below its floor is not one (a share of it would read backwards: the arm level
    with the ceiling would be at 100% for doing worse than the floor), nor is a difference whose
    error is unknown (one seed)."""
    return difference[1] > 0 and difference[0] > difference[1]


def gap_share(value: float, floor: tuple[float, float], ceiling: tuple[float, float]) -> float | None:
    """``(value − floor) / (ceiling − floor)`` of two (mean, 2 s.e.) ends; None where the ends differ
    by less than two standard errors (a share of a gap the seeds cannot tell from zero is noise)."""
    if not gap_is_open(gap(floor, ceiling)):
        return None
    return (value - floor[0]) / (ceiling[0] - floor[0])


def pca_2d(embeddings: torch.Tensor) -> torch.Tensor:
    """The first two principal components of ``[N, d]`` embeddings (figure 5.2)."""
    from sklearn.decomposition import PCA

    return torch.from_numpy(PCA(n_components=2).fit_transform(embeddings.double().numpy())).float()


def action_agreement(actions: torch.Tensor) -> torch.Tensor:
    """``[M, M]`` share of the N steps on which members i and j act alike.

    ``actions`` is ``[M, N, ...]``: member m's action at each of N shared steps (every opponent
    agent and every one-hot head of it); a step counts as agreement only if all of it is equal.

    Examples:
        >>> a = torch.tensor([[0, 1, 2, 3], [0, 1, 0, 0], [1, 1, 1, 1]])[..., None]
        >>> action_agreement(a)
        tensor([[1.0000, 0.5000, 0.2500],
                [0.5000, 1.0000, 0.2500],
                [0.2500, 0.2500, 1.0000]])
    """
    if actions.dim() < 2 or actions.shape[1] == 0:
        raise VomError(f"action_agreement needs actions [M, N, ...] with N >= 1, got {list(actions.shape)}")
    flat = actions.reshape(*actions.shape[:2], -1)  # [M, N, everything else]; [M, N] alone too
    same = (flat[:, None] == flat[None]).all(-1)  # [M, M, N]
    return same.float().mean(-1)

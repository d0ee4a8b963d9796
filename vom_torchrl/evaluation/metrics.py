"""Embedding metrics of chapter 5, as pure functions of tensors."""

from __future__ import annotations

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
        raise VomError(f"iicr wants embeddings [N, d] and labels [N], got {list(embeddings.shape)} and {list(labels.shape)}")
    groups = [embeddings[labels == a] for a in labels.unique()]
    if len(groups) < 2:
        raise VomError("iicr needs embeddings of at least two agents")
    intra = torch.stack([torch.cdist(g, g).mean() for g in groups]).mean()
    inter = torch.stack([
        torch.cdist(gi, gj).mean() for i, gi in enumerate(groups) for j, gj in enumerate(groups) if i != j
    ]).mean()
    return (intra / inter).item()

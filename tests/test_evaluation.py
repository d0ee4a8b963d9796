"""Evaluation metrics and plots of chapter 5."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import plot_embeddings, plot_return_curves
from vom_torchrl.evaluation.metrics import identification_accuracy, pca_2d


def _clusters(noise: float, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    centres = torch.eye(5, 10) * 10
    labels = torch.arange(100) % 5
    return centres[labels] + noise * torch.randn(100, 10, generator=g), labels


def test_identification_accuracy() -> None:
    embeddings, _ = _clusters(0.1)
    close, _ = _clusters(0.1, seed=1)
    assert identification_accuracy(embeddings, close, 5) == 1.0
    far = torch.randn(100, 10, generator=torch.Generator().manual_seed(2)) * 10
    assert identification_accuracy(embeddings, far, 5) < 0.6
    with pytest.raises(VomError, match="at least 5 episodes"):
        identification_accuracy(embeddings[:3], close[:3], 5)
    with pytest.raises(VomError, match="two \\[N, d\\] tensors of one shape"):
        identification_accuracy(embeddings, close[:, :3], 5)


def test_pca_and_plots(tmp_path: Path) -> None:
    embeddings, labels = _clusters(0.5)
    points = pca_2d(embeddings)
    assert points.shape == (100, 2)
    png = plot_embeddings(points, labels, tmp_path / "pca.png", "test")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    seeds = [([0, 10], [-5.0, -1.0]), ([0, 10], [-4.0, -2.0]), ([0], [-6.0])]  # the last seed still runs
    curves = plot_return_curves({"a": seeds, "b": seeds[:1]}, {"floor": -4.0, "ceiling": -2.0}, tmp_path / "c.png")
    assert curves.stat().st_size > 1000


def test_mean_and_two_standard_errors() -> None:
    from vom_torchrl.evaluation.curves import mean_and_2se

    mean, two_se = mean_and_2se([1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0) and two_se == pytest.approx(2 * 1.0 / 3 ** 0.5)
    assert mean_and_2se([4.0]) == (4.0, 0.0)

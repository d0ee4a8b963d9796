"""Chapter 5's metrics on hand-worked examples whose answer differs under each plausible mistake.

IICR (eq. 5.3) on groups of unequal size, so that including or excluding self-pairs, or pooling
pairs instead of averaging agents, gives another number; identification accuracy on unbalanced
clusters, so that a per-cluster average would differ from the per-episode share; the curves'
band as mean +- two standard errors, read back from the figure.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pytest
import torch

from vom_torchrl.errors import VomError
from vom_torchrl.evaluation import curves
from vom_torchrl.evaluation.curves import (
    mean_and_2se,
    plot_embeddings,
    plot_return_curves,
)
from vom_torchrl.evaluation.metrics import gap, gap_is_open, identification_accuracy, iicr, pca_2d, true_id_accuracy

#: a unit direction off the axes, so that an L1 (or any non-Euclidean) distance changes the numbers
DIRECTION = torch.tensor([0.6, 0.8], dtype=torch.float64)


def test_iicr_hand_worked_with_groups_of_unequal_size() -> None:
    """Agent A at positions {0, 2}, agent B at {10, 11, 15} along ``DIRECTION``.

    intra A: ordered pairs with self-pairs (eq. 5.3's 1/N_i^2): (0 + 2 + 2 + 0) / 4 = 1
    intra B: 2 (1 + 5 + 4) / 9 = 20/9; their mean over agents: (1 + 20/9) / 2 = 29/18
    inter: the six A-B distances 10, 11, 15, 8, 9, 13 average 11, both ways
    IICR = (29/18) / 11 = 29/198. (Without self-pairs it would be (2 + 10/3) / 2 / 11 = 8/33;
    pooling all intra pairs, 24/13/11.)
    """
    positions = torch.tensor([0.0, 10.0, 2.0, 11.0, 15.0], dtype=torch.float64)  # interleaved on purpose
    labels = torch.tensor([3, 7, 3, 7, 7])  # ids need not be 0..k-1
    embeddings = positions[:, None] * DIRECTION
    assert iicr(embeddings, labels) == pytest.approx(29 / 198, rel=1e-9)


def test_iicr_averages_agents_not_pairs_with_three_agents() -> None:
    """Three agents, sizes 1, 2, 3 on a line: intra (0 + 1/2 + 4/3) / 3; inter the mean over the
    six ordered agent pairs of their mean distance."""
    a, b, c = [0.0], [4.0, 5.0], [20.0, 21.0, 23.0]
    positions = torch.tensor(a + b + c, dtype=torch.float64)
    labels = torch.tensor([0] + [1] * 2 + [2] * 3)

    def mean_distance(x: list[float], y: list[float]) -> float:
        return sum(abs(i - j) for i in x for j in y) / (len(x) * len(y))

    intra = (mean_distance(a, a) + mean_distance(b, b) + mean_distance(c, c)) / 3
    assert intra == pytest.approx((0 + 0.5 + 4 / 3) / 3)  # c: 2 (1 + 3 + 2) / 9
    inter = sum(mean_distance(x, y) for x in (a, b, c) for y in (a, b, c) if x is not y) / 6
    assert iicr(positions[:, None] * DIRECTION, labels) == pytest.approx(intra / inter, rel=1e-9)


def test_identification_accuracy_on_unbalanced_clusters() -> None:
    """Clusters of 6, 2 and 1 episodes; 5 of the first, none of the second and the one of the third
    are inferred inside their true cluster: 6 of 9 episodes (a mean over clusters would give 11/18)."""
    centres = torch.tensor([[0.0, 0.0], [20.0, 0.0], [0.0, 20.0]])
    true = torch.tensor([0] * 6 + [1] * 2 + [2])
    offsets = 0.1 * torch.tensor([[(i % 3) - 1.0, (i % 2) - 0.5] for i in range(9)])
    embeddings = centres[true] + offsets
    landed = torch.tensor([0, 0, 0, 0, 0, 2, 0, 2, 2])  # the cluster each inference embedding lands in
    inferred = centres[landed] - offsets
    assert identification_accuracy(embeddings, inferred, 3) == pytest.approx(6 / 9)
    # the answer does not depend on which cluster k-means calls 0: permute the episodes
    order = torch.randperm(9, generator=torch.Generator().manual_seed(0))
    assert identification_accuracy(embeddings[order], inferred[order], 3, seed=5) == pytest.approx(6 / 9)


def test_true_id_accuracy_matches_clusters_to_members_one_to_one() -> None:
    """Nine episodes of three members, in clusters named 2, 0, 1 for members 0, 1, 2. Member 0's
    episodes land 3 in cluster 2 and 1 in cluster 0; member 1's 2 in cluster 0; member 2's 1 in
    cluster 0 and 2 in cluster 1. The best one-to-one match is 2->0, 0->1, 1->2: 3 + 2 + 2 = 7 of 9.
    Cluster 0 alone holds 4 episodes, but it can name one member only."""
    clusters = torch.tensor([2, 2, 2, 0, 0, 0, 0, 1, 1])
    labels = torch.tensor([0, 0, 0, 0, 1, 1, 2, 2, 2])
    assert true_id_accuracy(clusters, labels, 3) == pytest.approx(7 / 9)
    # renaming the clusters does not change it
    assert true_id_accuracy((clusters + 1) % 3, labels, 3) == pytest.approx(7 / 9)
    with pytest.raises(VomError, match="true-id accuracy"):
        true_id_accuracy(clusters[:3], labels, 3)


def test_gap_and_its_two_standard_errors_by_hand() -> None:
    """(−6 ± 0.6) − (−10 ± 0.8) = 4 ± 1.0 (the errors add in quadrature); open only beyond 2 s.e."""
    difference = gap((-10.0, 0.8), (-6.0, 0.6))
    assert difference == pytest.approx((4.0, 1.0))
    assert gap_is_open(difference)
    assert not gap_is_open(gap((-10.0, 0.8), (-9.2, 0.6)))
    assert not gap_is_open((5.0, 0.0))  # one seed: the error is unknown
    assert not gap_is_open(gap((-6.0, 0.6), (-10.0, 0.8)))  # a ceiling below its floor: no gap to close


def test_mean_and_two_standard_errors_by_hand() -> None:
    """Values 1, 2, 6: mean 3, sample std sqrt(7) (unbiased: (4 + 1 + 9) / 2), 2 s.e. 2 sqrt(7/3)."""
    mean, two_se = mean_and_2se([1.0, 2.0, 6.0])
    assert mean == pytest.approx(3.0) and two_se == pytest.approx(2 * (7 / 3) ** 0.5)
    assert mean_and_2se([1.0, 3.0]) == pytest.approx((2.0, 2 * 2 ** 0.5 / 2 ** 0.5))


def test_pca_keeps_the_two_largest_directions() -> None:
    """Points spread 10 along x, 3 along y and 0.1 along z: the components are x then y (up to sign)."""
    g = torch.Generator().manual_seed(0)
    points = torch.randn(200, 3, generator=g) * torch.tensor([10.0, 3.0, 0.1])
    projected = pca_2d(points)
    assert projected.shape == (200, 2)
    centred = points - points.mean(0)
    for k in range(2):
        assert abs(torch.corrcoef(torch.stack([projected[:, k], centred[:, k]]))[0, 1]) > 0.99


@pytest.fixture
def figure(monkeypatch: pytest.MonkeyPatch):
    """The figure a plot function drew, kept open so the test can read it back."""
    made: list = []
    subplots = plt.subplots

    def keep(*args, **kwargs):
        fig, ax = subplots(*args, **kwargs)
        made.append((fig, ax))
        return fig, ax

    monkeypatch.setattr(curves.plt, "subplots", keep)
    monkeypatch.setattr(curves.plt, "close", lambda fig: None)
    yield made
    for fig, _ in made:
        plt.close(fig)


def test_return_curves_draw_the_mean_and_a_two_standard_error_band(figure, tmp_path: Path) -> None:
    seeds = [([0, 10, 20], [-5.0, -1.0, 0.0]), ([0, 10, 20], [-4.0, -2.0, 1.0]), ([0, 10], [-6.0, -3.0])]
    plot_return_curves({"a": seeds, "b": seeds[:1]}, {"floor": -4.0, "ceiling": -2.0}, tmp_path / "c.png", "t")
    (_, ax), = figure
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"a (3 seeds)", "b", "floor (-4.00)", "ceiling (-2.00)"}
    # the mean over seeds on the frames every seed reached (the third seed is still running)
    assert list(lines["a (3 seeds)"].get_xdata()) == [0, 10]
    expected = [mean_and_2se([-5.0, -4.0, -6.0]), mean_and_2se([-1.0, -2.0, -3.0])]
    assert list(lines["a (3 seeds)"].get_ydata()) == pytest.approx([m for m, _ in expected])
    assert list(lines["b"].get_ydata()) == pytest.approx([-5.0, -1.0, 0.0])
    assert list(lines["floor (-4.00)"].get_ydata()) == [-4.0, -4.0]
    # one band (a single seed has none), from mean - 2 s.e. to mean + 2 s.e.
    (band,) = ax.collections
    ys = band.get_paths()[0].vertices[:, 1]
    assert min(ys) == pytest.approx(min(m - e for m, e in expected))
    assert max(ys) == pytest.approx(max(m + e for m, e in expected))
    # the y range: from the references' span below the lowest reference, to above the best mean
    span = 2.0
    assert ax.get_ylim() == pytest.approx((min(-4.0 - 1.5 * span, -2.0 - 0.2 * span, 0.0 - 0.2 * span),
                                           max(-2.0, -1.5, 0.0) + 0.2 * span))
    assert ax.get_title() == "t" and ax.get_xlabel() == "environment frames"
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"


def test_embedding_plot_colours_each_opponent(figure, tmp_path: Path) -> None:
    points = torch.tensor([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0], [6.0, 7.0]])
    labels = torch.tensor([1, 0, 1, 1])
    plot_embeddings(points, labels, tmp_path / "e.png", "pca")
    (_, ax), = figure
    groups = {c.get_label(): c.get_offsets().tolist() for c in ax.collections}
    assert groups == {"opponent 0": [[2.0, 3.0]], "opponent 1": [[0.0, 1.0], [4.0, 5.0], [6.0, 7.0]]}
    assert ax.get_title() == "pca"


def test_metrics_refuse_mismatched_shapes_and_accept_the_smallest_input() -> None:
    """Each shape check on its own (labels of another length with 2-D embeddings; 1-D embeddings),
    and k-means on exactly ``pool_size`` episodes, the smallest input it can cluster."""
    from vom_torchrl.errors import VomError

    with pytest.raises(VomError, match=r"got \[4, 2\] and \[3\]"):
        iicr(torch.zeros(4, 2), torch.zeros(3, dtype=torch.long))
    with pytest.raises(VomError, match=r"got \[4\] and \[4\]"):
        iicr(torch.zeros(4), torch.zeros(4, dtype=torch.long))
    points = 10 * torch.eye(3, 5)  # five features, so that "got 2" can only be the episode count
    assert identification_accuracy(points, points + 0.1, 3) == 1.0
    with pytest.raises(VomError, match="needs at least 3 episodes, got 2"):
        identification_accuracy(points[:2], points[:2], 3)

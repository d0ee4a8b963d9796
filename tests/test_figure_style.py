"""The figures look as designed: the README's figures are compared across runs, so their styling
(line widths, colours, the dashed references, the y range, labels, size and resolution) is part of
what they say. Each figure is caught just before it is closed and read back."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
import torch
from matplotlib.colors import to_rgba

from vom_torchrl.evaluation import curves


@pytest.fixture
def caught(monkeypatch: pytest.MonkeyPatch) -> list:
    figures: list = []
    close = curves.plt.close

    def catch(fig):
        figures.append(fig)
        close(fig)

    monkeypatch.setattr(curves.plt, "close", catch)
    return figures


def _png_size(path: Path) -> tuple[int, int]:
    width, height = struct.unpack(">II", path.read_bytes()[16:24])
    return width, height


def test_return_curves_style(tmp_path: Path, caught: list) -> None:
    runs = {"tom": [([0, 10, 20], [-30.0, -20.0, -12.0]), ([0, 10, 20], [-28.0, -18.0, -10.0]),
                    ([0, 10, 20], [-31.0, -19.0, -11.0])],
            "nom": [([0, 10, 20], [-30.0, -25.0, -16.0])]}
    references = {"centroid": -13.0, "decoding": -6.0}
    out = curves.plot_return_curves(runs, references, tmp_path / "c.png", title="Figure 5.4")
    (fig,) = caught
    (ax,) = fig.axes
    assert tuple(fig.get_size_inches()) == (7, 4.2) and _png_size(out) == (840, 504)  # dpi 120
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()) == ("environment frames", "greedy episode return",
                                                                   "Figure 5.4")
    tom, nom, centroid, decoding = ax.get_lines()
    assert (tom.get_label(), nom.get_label()) == ("tom (3 seeds)", "nom")
    assert tom.get_linewidth() == 1.8 and nom.get_linewidth() == 1.8 and tom.get_linestyle() == "-"
    assert tom.get_color() == "C0" and nom.get_color() == "C1"
    assert [c.get_linestyle() for c in (centroid, decoding)] == ["--", "--"]
    assert [c.get_linewidth() for c in (centroid, decoding)] == [1.2, 1.2]
    assert [c.get_color() for c in (centroid, decoding)] == ["C2", "C3"]
    assert centroid.get_label() == "centroid (-13.00)"
    (band,) = ax.collections  # one band: only tom has several seeds
    assert band.get_alpha() == 0.2 and tuple(band.get_facecolor()[0][:3]) == to_rgba("C0")[:3]
    span = 7.0  # decoding - centroid
    assert ax.get_ylim() == pytest.approx((-13.0 - 1.5 * span, -6.0 + 0.2 * span))
    legend = ax.get_legend()
    assert legend._loc == 4 and legend.get_texts()[0].get_fontsize() == 8  # lower right
    assert ax.xaxis.get_gridlines()[0].get_alpha() == 0.3


def test_return_curves_without_references_keep_matplotlib_limits(tmp_path: Path, caught: list) -> None:
    curves.plot_return_curves({"a": [([0, 1], [-5.0, -1.0])], "b": [([0, 1], [-9.0, -8.0])]}, {}, tmp_path / "c.png")
    (ax,) = caught[0].axes
    assert ax.get_ylim()[0] < -9.0 and ax.get_ylim()[1] > -1.0 and not ax.collections  # one seed each: no bands
    assert ax.get_title() == ""


def test_every_curve_of_two_or_more_seeds_gets_a_band_in_its_colour(tmp_path: Path, caught: list) -> None:
    two = [([0, 1], [-5.0, -1.0]), ([0, 1], [-6.0, -2.0])]
    curves.plot_return_curves({"a": two, "b": two}, {}, tmp_path / "c.png")
    (ax,) = caught[0].axes
    assert [tuple(b.get_facecolor()[0][:3]) for b in ax.collections] == [to_rgba("C0")[:3], to_rgba("C1")[:3]]


def test_one_reference_line_still_sets_a_range(tmp_path: Path, caught: list) -> None:
    """With one reference the spread is zero; the range hugs the reference and the curve."""
    curves.plot_return_curves({"a": [([0, 1], [-12.0, -11.0])]}, {"only": -10.0}, tmp_path / "c.png")
    (ax,) = caught[0].axes
    assert ax.get_ylim() == pytest.approx((-11.0, -10.0), abs=1e-3)


def test_a_finish_below_the_references_stays_in_view(tmp_path: Path, caught: list) -> None:
    """A curve that ends far below the floor is not cut off by the y range."""
    curves.plot_return_curves({"a": [([0, 1], [-5.0, -40.0])]}, {"lo": -10.0, "hi": -8.0}, tmp_path / "c.png")
    (ax,) = caught[0].axes
    assert ax.get_ylim()[0] == pytest.approx(-40.0 - 0.2 * 2.0)


def test_embeddings_style(tmp_path: Path, caught: list) -> None:
    points, labels = torch.randn(12, 2), torch.arange(12) % 3
    curves.plot_embeddings(points, labels, tmp_path / "untitled.png")
    assert caught.pop().axes[0].get_title() == ""
    out = curves.plot_embeddings(points, labels, tmp_path / "e.png", title="Figure 5.2")
    (fig,) = caught
    (ax,) = fig.axes
    assert tuple(fig.get_size_inches()) == (5, 4.5) and _png_size(out) == (600, 540)
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()) == ("principal component 1", "principal component 2",
                                                                   "Figure 5.2")
    assert [c.get_label() for c in ax.collections] == ["opponent 0", "opponent 1", "opponent 2"]
    assert all(c.get_sizes()[0] == 10 and c.get_alpha() == 0.7 for c in ax.collections)
    assert ax.get_legend().get_texts()[0].get_fontsize() == 8


def test_grouped_points_keep_each_pools_colour_where_an_arm_did_not_play_it(tmp_path: Path, caught: list) -> None:
    """oracle_id plays no pool of another size: its group lacks that point, and the next label's
    points keep their own colour and offset."""
    groups = {"nom": {"own": (-10.0, 1.0), "unseen": (-13.0, 0.5)}, "oracle_id": {"own": (-8.0, 0.4)}}
    out = curves.plot_grouped_points(groups, tmp_path / "g.png", title="against pools")
    (ax,) = caught[0].axes
    assert _png_size(out)[0] > 0 and ax.get_title() == "against pools"
    own, unseen = ax.containers  # one errorbar per label
    assert own.lines[0].get_color() == "C0" and unseen.lines[0].get_color() == "C1"
    assert list(own.lines[0].get_xdata()) == pytest.approx([-0.175, 0.825])  # both arms, first offset
    assert list(unseen.lines[0].get_ydata()) == [-13.0]  # nom only
    assert [t.get_text() for t in ax.get_xticklabels()] == ["nom", "oracle_id"]

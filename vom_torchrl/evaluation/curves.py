"""Return curves as a PNG: one line per run, dashed lines for reference policies."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on servers or in CI
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from vom_torchrl.io import atomic_write  # noqa: E402


def plot_return_curves(
    curves: dict[str, tuple[list[int], list[float]]],
    references: dict[str, float],
    path: str | Path,
    title: str = "",
) -> Path:
    """``curves``: name -> (frames, greedy return); ``references``: name -> constant return."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, (frames, values) in curves.items():
        ax.plot(frames, values, label=name, linewidth=1.8)
    for i, (name, value) in enumerate(references.items()):
        ax.axhline(value, linestyle="--", color=f"C{len(curves) + i}", linewidth=1.2, label=f"{name} ({value:.2f})")
    if references:  # the first, random-policy evaluations would squash the interesting range
        low, high = min(references.values()), max(references.values())
        top = max([high, *(max(v) for _, v in curves.values() if v)])
        ax.set_ylim(low - 1.5 * (high - low), top + 0.2 * (high - low))
    ax.set_xlabel("environment frames")
    ax.set_ylabel("greedy episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = atomic_write(path, lambda p: fig.savefig(p, dpi=120, format="png"))
    plt.close(fig)
    return out


def plot_embeddings(points: torch.Tensor, labels: torch.Tensor, path: str | Path, title: str = "") -> Path:
    """A scatter of 2-D embeddings coloured by opponent id (figure 5.2)."""
    fig, ax = plt.subplots(figsize=(5, 4.5))
    for member in sorted(set(labels.tolist())):
        chosen = labels == member
        ax.scatter(points[chosen, 0], points[chosen, 1], s=10, alpha=0.7, label=f"opponent {member}")
    ax.set_xlabel("principal component 1")
    ax.set_ylabel("principal component 2")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = atomic_write(path, lambda p: fig.savefig(p, dpi=120, format="png"))
    plt.close(fig)
    return out

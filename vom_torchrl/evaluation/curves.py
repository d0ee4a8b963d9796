"""Figures as PNG files: return curves (mean and two standard errors over seeds), embeddings,
matrices and grouped points with their whiskers."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on servers or in CI
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from vom_torchrl.io import atomic_write  # noqa: E402

Series = tuple[list[int], list[float]]


def mean_and_2se(values: list[float]) -> tuple[float, float]:
    """Mean and two standard errors of the mean (0 for a single value), as the thesis plots them."""
    t = torch.tensor(values, dtype=torch.float64)
    if len(values) < 2:
        return t.mean().item(), 0.0
    return t.mean().item(), (2 * t.std() / len(values) ** 0.5).item()


def _save(fig: plt.Figure, path: str | Path) -> Path:
    """Every figure's ending: laid out, written atomically at 120 dpi, closed."""
    fig.tight_layout()
    out = atomic_write(path, lambda p: fig.savefig(p, dpi=120, format="png"))
    plt.close(fig)
    return out


def plot_return_curves(
    curves: dict[str, list[Series]],
    references: dict[str, float],
    path: str | Path,
    title: str = "",
) -> Path:
    """``curves``: name -> one (frames, greedy return) series per seed, drawn as the mean with a band
    of two standard errors; ``references``: name -> constant return, drawn dashed."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    tops, finals = [], []
    for i, (name, runs) in enumerate(curves.items()):
        length = min(len(values) for _, values in runs)  # seeds still running may be shorter
        frames = runs[0][0][:length]
        stats = [mean_and_2se([values[k] for _, values in runs]) for k in range(length)]
        mean = [m for m, _ in stats]
        label = name if len(runs) == 1 else f"{name} ({len(runs)} seeds)"
        ax.plot(frames, mean, label=label, linewidth=1.8, color=f"C{i}")
        if len(runs) > 1:
            ax.fill_between(frames, [m - e for m, e in stats], [m + e for m, e in stats], color=f"C{i}", alpha=0.2)
        tops.append(max(mean))
        finals.append(mean[-1])
    for i, (name, value) in enumerate(references.items()):
        ax.axhline(value, linestyle="--", color=f"C{len(curves) + i}", linewidth=1.2, label=f"{name} ({value:.2f})")
    if references:  # the first, random-policy evaluations would squash the interesting range
        low, high = min(references.values()), max(references.values())
        span = max(high - low, 1e-6)
        ax.set_ylim(min([low - 1.5 * span, *(f - 0.2 * span for f in finals)]), max([high, *tops]) + 0.2 * span)
    ax.set_xlabel("environment frames")
    ax.set_ylabel("greedy episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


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
    return _save(fig, path)


def plot_matrix(mean: torch.Tensor, two_se: torch.Tensor, path: str | Path, title: str = "",
                rows: str = "best response to member", cols: str = "plays member") -> Path:
    """An ``[R, C]`` heat map with each cell's mean ± 2 s.e. written in it (a cross-play matrix)."""
    fig, ax = plt.subplots(figsize=(1.2 * mean.shape[1] + 2, 1.0 * mean.shape[0] + 1.5))
    image = ax.imshow(mean.numpy(), cmap="viridis")
    for i in range(mean.shape[0]):
        for j in range(mean.shape[1]):
            ax.text(j, i, f"{mean[i, j]:.1f}\n±{two_se[i, j]:.1f}", ha="center", va="center", fontsize=7,
                    color="white")
    ax.set_xticks(range(mean.shape[1]))
    ax.set_yticks(range(mean.shape[0]))
    ax.set_xlabel(cols)
    ax.set_ylabel(rows)
    ax.set_title(title)
    fig.colorbar(image, ax=ax, label="greedy return")
    return _save(fig, path)


def plot_grouped_points(groups: dict[str, dict[str, tuple[float, float]]], path: str | Path, title: str = "",
                        ylabel: str = "greedy episode return") -> Path:
    """Means with two-standard-error whiskers, side by side per group: ``groups`` maps a group (an
    arm) to its points (a pool it played -> mean and 2 s.e.). Points, not bars, since returns are
    negative and their differences small against their size; a point a group lacks is left out, so
    every label keeps its colour and place."""
    labels = list(dict.fromkeys(label for points in groups.values() for label in points))
    step = 0.7 / max(len(labels), 1)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(groups) + 2), 4.2))
    for i, label in enumerate(labels):
        at = [g - 0.35 + step * (i + 0.5) for g, name in enumerate(groups) if label in groups[name]]
        values = [groups[name][label] for name in groups if label in groups[name]]
        ax.errorbar(at, [m for m, _ in values], yerr=[e for _, e in values], fmt="o", capsize=3, color=f"C{i}",
                    label=label)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(list(groups))
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return _save(fig, path)

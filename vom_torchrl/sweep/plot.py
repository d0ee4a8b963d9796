"""The sweep's summary figure: the objective trial by trial with the best so far, and against
each dimension of the space."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vom_torchrl.io import atomic_write  # noqa: E402


def plot_sweep(rows: list[dict], dimensions: list[str], path: Path, maximize: bool, title: str) -> Path:
    """``rows`` as the CSV holds them (``trial``, ``objective`` and one column per dimension)."""
    done = [r for r in rows if r["status"] == "ok"]
    panels = 1 + len(dimensions)
    columns = min(panels, 3)
    lines = math.ceil(panels / columns)
    fig, axes = plt.subplots(lines, columns, figsize=(4.2 * columns, 3.2 * lines), squeeze=False)
    flat = axes.flatten()
    trials = [int(r["trial"]) for r in done]
    values = [float(r["objective"]) for r in done]
    best, running = [], None
    for v in values:
        running = v if running is None else (max(running, v) if maximize else min(running, v))
        best.append(running)
    flat[0].plot(trials, values, "o", color="C0", markersize=4, label="trial")
    flat[0].step(trials, best, where="post", color="C1", linewidth=1.5, label="best so far")
    flat[0].set(xlabel="trial", ylabel="objective", title=title)
    flat[0].legend(fontsize=8)
    for ax, name in zip(flat[1:], dimensions):
        labels = [str(r[name]) for r in done]
        order = sorted(set(labels), key=lambda s: (_number(s) is None, _number(s) or 0.0, s))
        ax.plot([order.index(s) for s in labels], values, "o", color="C0", markersize=4, alpha=0.6)
        ax.set_xticks(range(len(order)), order, fontsize=7, rotation=30)
        ax.set(xlabel=name, ylabel="objective")
    for ax in flat[panels:]:
        ax.axis("off")
    for ax in flat[:panels]:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
    return path


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None

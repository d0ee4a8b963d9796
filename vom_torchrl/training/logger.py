"""Metrics: a CSV file always, offline wandb when asked; names follow BenchMARL (``train/...``)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write_text

FIELDS = ("frames", "metric", "value")


class MetricsLogger:
    """Appends ``frames, metric, value`` rows to ``run_dir/metrics.csv`` (long format)."""

    def __init__(self, run_dir: Path, config: dict[str, Any], use_wandb: bool = False, project: str = "vom-torchrl") -> None:
        self.path = run_dir / "metrics.csv"
        if not self.path.exists():
            atomic_write_text(self.path, ",".join(FIELDS) + "\n")
        self._wandb = None
        if use_wandb:
            try:
                import wandb
            except ImportError:
                raise VomError("wandb logging needs the extra: pip install 'vom-torchrl[wandb]'") from None
            self._wandb = wandb.init(
                project=project, dir=str(run_dir), config=config, mode="offline",
                name=run_dir.name, id=run_dir.name.replace("/", "-"), resume="allow",
            )

    def log(self, frames: int, metrics: dict[str, float]) -> None:
        with self.path.open("a", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            for name, value in metrics.items():
                writer.writerow([frames, name, f"{value:.6g}"])
        if self._wandb is not None:
            self._wandb.log(metrics, step=frames)

    def truncate(self, frames: int) -> None:
        """Drop rows past ``frames``: what a killed run logged after its last checkpoint."""
        rows = [r for r in read_metrics(self.path) if int(r["frames"]) <= frames]
        text = ",".join(FIELDS) + "\n" + "".join(f"{r['frames']},{r['metric']},{r['value']}\n" for r in rows)
        atomic_write_text(self.path, text)

    def close(self) -> None:
        if self._wandb is not None:
            self._wandb.finish()


def read_metrics(path: str | Path) -> list[dict[str, str]]:
    """The rows of a ``metrics.csv``; a last line cut short by a kill is skipped."""
    with Path(path).open(newline="") as f:
        return [r for r in csv.DictReader(f) if r.get("value") not in (None, "")]


def metric_series(path: str | Path, name: str) -> tuple[list[int], list[float]]:
    rows = [r for r in read_metrics(path) if r["metric"] == name]
    return [int(r["frames"]) for r in rows], [float(r["value"]) for r in rows]

"""Metrics: a CSV file always, offline wandb (TorchRL's ``WandbLogger``) when asked; names follow
BenchMARL (``train/...``).

The CSV is this package's own long format (``frames, metric, value``), not TorchRL's
``CSVLogger`` (one file per scalar): a resumed run truncates it to its checkpoint in one atomic
write, and the report and ``vom plot`` read it as one table.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger

from vom_torchrl.errors import VomError
from vom_torchrl.extras import require
from vom_torchrl.io import atomic_write_text, with_filename

FIELDS = ("frames", "metric", "value")


class MetricsLogger(Logger):
    """A TorchRL :class:`~torchrl.record.loggers.Logger` that appends ``frames, metric, value`` rows
    to ``run_dir/metrics.csv`` (long format), with TorchRL's offline ``WandbLogger`` beside it when
    asked; ``step`` is the run's frame count. It logs scalars only: a run's videos and histograms
    have no place in the table the report reads."""

    def __init__(self, run_dir: Path, config: dict[str, Any], use_wandb: bool = False,
                 project: str = "vom-torchrl") -> None:
        self.path = run_dir / "metrics.csv"
        super().__init__(exp_name=run_dir.name, log_dir=str(run_dir))
        self._wandb = None
        if use_wandb:
            require("wandb", "wandb", "wandb: true")  # TorchRL's logger needs it: say which extra is missing
            from torchrl.record.loggers.wandb import WandbLogger

            self._wandb = WandbLogger(run_dir.name, offline=True, save_dir=str(run_dir),
                                      id=run_dir.name.replace("/", "-"), project=project, config=config,
                                      log_env_packages=False)

    def _create_experiment(self) -> Path:
        """The CSV itself, its header written once."""
        if not self.path.exists():
            atomic_write_text(self.path, ",".join(FIELDS) + "\n")
        return self.path

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        self.log_metrics({name: value}, step)

    def log_metrics(self, metrics: dict[str, Any], step: int | None = None, *,
                    keys_sep: str = "/") -> dict[str, Any]:
        """One row per metric at frame ``step``, in one append (TorchRL's default logs one scalar at a time)."""
        frames = 0 if step is None else step
        try:
            with self.path.open("a", newline="") as f:
                writer = csv.writer(f, lineterminator="\n")
                for name, value in metrics.items():
                    writer.writerow([frames, name, f"{value:.6g}"])
        except OSError as err:
            raise with_filename(err, self.path) from None
        if self._wandb is not None:
            self._wandb.log_metrics(metrics, step=frames)
        return metrics

    def log_hparams(self, cfg: Any) -> None:
        """To wandb, where there is one; the CSV's run keeps its config in ``config.yaml``."""
        if self._wandb is not None:
            self._wandb.log_hparams(cfg)

    def log_video(self, name: str, video: Any, step: int | None = None, **kwargs: Any) -> None:
        raise NotImplementedError("metrics.csv holds scalars; log videos with TorchRL's WandbLogger or CSVLogger")

    def log_histogram(self, name: str, data: Any, **kwargs: Any) -> None:
        raise NotImplementedError("metrics.csv holds scalars; log histograms with TorchRL's WandbLogger")

    def __repr__(self) -> str:
        return f"MetricsLogger({self.path})"

    def reset(self) -> None:
        """Only the header: a run that starts from frame 0 replaces whatever an earlier attempt logged."""
        atomic_write_text(self.path, ",".join(FIELDS) + "\n")

    def truncate(self, frames: int) -> None:
        """Drop rows past ``frames``: what a killed run logged after its last checkpoint."""
        atomic_write_text(self.path, metrics_text([r for r in read_metrics(self.path) if int(r["frames"]) <= frames]))

    def shutdown(self, timeout: float | None = None) -> None:
        if self._wandb is not None:
            self._wandb.experiment.finish()
            self._wandb = None


#: characters wandb refuses in a run id (the run folder's name is the id)
WANDB_REFUSED = ":;,#?/'"


def check_wandb_run_name(name: str) -> None:
    bad = sorted({c for c in name if c in WANDB_REFUSED})
    if bad:
        raise VomError(f"run name {name!r} cannot be a wandb run id (it holds {' '.join(bad)}): choose another run_dir")


def metrics_text(rows: list[dict[str, str]]) -> str:
    """``rows`` of :func:`read_metrics` as the text of a metrics file, header first."""
    return ",".join(FIELDS) + "\n" + "".join(f"{r['frames']},{r['metric']},{r['value']}\n" for r in rows)


def eval_curve_text(path: str | Path) -> str:
    """The ``eval/`` rows of a ``metrics.csv`` as a file's text: the curve a results folder keeps."""
    return metrics_text([r for r in read_metrics(path) if r["metric"].startswith("eval/")])


def read_metrics(path: str | Path) -> list[dict[str, str]]:
    """The rows of a ``metrics.csv``; a last line cut short by a kill is skipped, any other damage
    (a foreign header, a frame count or value that is not a number) is refused in one line."""
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        try:
            rows = [r for r in reader if r.get("value") not in (None, "")]
        except (csv.Error, UnicodeDecodeError) as err:
            raise VomError(f"damaged metrics.csv in {path.parent}: {err}") from None
    if tuple(reader.fieldnames or ()) != FIELDS:
        raise VomError(f"damaged metrics.csv in {path.parent}: header {reader.fieldnames}, expected {list(FIELDS)}")
    for line, row in enumerate(rows, start=2):
        try:
            int(row["frames"]), float(row["value"])
        except (TypeError, ValueError):
            raise VomError(f"damaged metrics.csv in {path.parent}: row {line} is {list(row.values())}") from None
    return rows


def metric_series(path: str | Path, name: str) -> tuple[list[int], list[float]]:
    """The ``(frames, values)`` of one metric (empty if the run never logged it); a damaged file is
    refused in one line."""
    rows = [r for r in read_metrics(path) if r["metric"] == name]
    return [int(r["frames"]) for r in rows], [float(r["value"]) for r in rows]

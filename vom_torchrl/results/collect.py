"""Copy a finished ``vom run`` folder's small outputs into a results folder that git can hold.

Kept: the tables (``results.json``, ``report.md``), what was run (``pipeline.yaml``,
``provenance.json``) and per arm and seed its ``config.yaml``, ``result.json`` and evaluation curve
(``curve.csv``: the ``eval/`` rows of its ``metrics.csv``), and each game played against another
pool after training (``eval_pools/POOL/ARM-sSEED.json``). Left out: checkpoints, datasets,
models, logs and figures, which are large or made again from the run folder.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write_text
from vom_torchrl.training.logger import eval_curve_text

FOLDER_FILES = ("results.json", "report.md", "pipeline.yaml", "provenance.json")
ARM_FILES = ("config.yaml", "result.json")
CURVE = "curve.csv"
EVAL_POOLS = "eval_pools"  # one JSON per game played after training (``eval_pools/POOL/ARM-sSEED.json``)


def collect_results(run_folder: Path, dest: Path) -> list[Path]:
    """Write ``dest`` from ``run_folder`` (a finished pipeline: every file above present); an arm
    in ``dest`` that the run folder no longer has is removed, so ``dest`` is that folder's image."""
    missing = [name for name in FOLDER_FILES if not (run_folder / name).is_file()]
    if missing:
        raise VomError(f"{run_folder} lacks {', '.join(missing)}: is it a finished vom run folder?")
    arms = sorted(p for p in (run_folder / "arms").iterdir() if p.is_dir()) if (run_folder / "arms").is_dir() else []
    for arm in arms:
        lacking = [name for name in (*ARM_FILES, "metrics.csv") if not (arm / name).is_file()]
        if lacking:
            raise VomError(f"{arm} lacks {', '.join(lacking)}: is its run finished?")
    written = [_copy(run_folder / name, dest / name) for name in FOLDER_FILES]
    for arm in arms:
        written += [_copy(arm / name, dest / "arms" / arm.name / name) for name in ARM_FILES]
        written.append(atomic_write_text(dest / "arms" / arm.name / CURVE, eval_curve_text(arm / "metrics.csv")))
    games = sorted((run_folder / EVAL_POOLS).glob("*/*.json")) if (run_folder / EVAL_POOLS).is_dir() else []
    written += [_copy(game, dest / game.relative_to(run_folder)) for game in games]
    if (dest / EVAL_POOLS).is_dir():
        for stale in (p for p in (dest / EVAL_POOLS).glob("*/*.json") if run_folder / p.relative_to(dest) not in games):
            stale.unlink()
    kept = {arm.name for arm in arms}
    for stale in (p for p in (dest / "arms").iterdir() if p.is_dir() and p.name not in kept):
        shutil.rmtree(stale)
    return written


def _copy(source: Path, target: Path) -> Path:
    return atomic_write_text(target, source.read_text())

"""The table of one pool played after training (``eval_pools``, ``holdout``, switching members).

The pipeline's report and ``vom results table`` render it from the same rows, those ``results.json``
keeps under ``eval_pools``, so a committed table and the run's report cannot differ.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

#: what every row of ``results.json``'s ``eval_pools`` holds
ROW_KEYS = ("mean", "two_se", "per_seed", "own_pool", "true_id_accuracy")


def plus_minus(mean: float, err: float, digits: int = 2) -> str:
    return f"{mean:.{digits}f} ± {err:.{digits}f}"


def percent(fraction: float, err: float) -> str:
    """A fraction and its error as percentages, one decimal: the identification columns."""
    return f"{plus_minus(100 * fraction, 100 * err, 1)}%"


def eval_pool_table(label: str, rows: dict[str, dict[str, Any]], arms: Sequence[str], about: str = "") -> str:
    """``label``'s table: every arm of ``arms`` in order, its return there beside its return against
    its own pool, and its true-id accuracy there (2 s.e.). An arm without a row did not play:
    only ``oracle_id`` is left out, since it reads the member ids of a pool of its own size."""
    lines = [f"**Against `{label}`**{f' ({about})' if about else ''}", "",
             "| arm | return there (mean ± 2 s.e.) | against its own pool | seeds | true-id accuracy |",
             "|---|---:|---:|---:|---:|"]
    for arm in arms:
        row = rows.get(arm)
        if row is None:
            lines.append(f"| {arm} | not played: it reads its own pool's member ids | | | |")
            continue
        ids = row["true_id_accuracy"]
        cell = "" if ids is None else percent(*ids)
        lines.append(f"| {arm} | {plus_minus(row['mean'], row['two_se'])} | {plus_minus(*row['own_pool'])} "
                     f"| {len(row['per_seed'])} | {cell} |")
    return "\n".join(lines) + "\n"

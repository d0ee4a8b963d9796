"""``vom results figure``: the pools a run played after training (``eval_pools``, ``holdout``,
switching members), drawn from its committed ``results.json`` beside each arm's return against its
own pool: docs/generalisation.md's figures, made from the same files as its tables."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import mean_and_2se, plot_grouped_points
from vom_torchrl.results.holdout import holdout_folders, left_out_returns
from vom_torchrl.results.pool_size import pool_size_points, pool_size_results
from vom_torchrl.results.read import TaskResults
from vom_torchrl.results.tables import read_merged


def eval_pool_points(task: TaskResults) -> dict[str, dict[str, tuple[float, float]]]:
    """arm -> {its own pool, then every pool it played after training -> mean and 2 s.e.}."""
    pools = task.summary.get("eval_pools") or {}
    if not pools:
        raise VomError(f"{task.folder} holds no pool played after training (eval_pools): nothing to draw")
    own = f"own pool ({task.pool})"
    return {arm: {own: mean_and_2se(task.returns(arm)),
                  **{name: (rows[arm]["mean"], rows[arm]["two_se"]) for name, rows in pools.items() if arm in rows}}
            for arm in task.arms}


def holdout_points(runs: list[tuple[int, TaskResults]]) -> dict[str, dict[str, tuple[float, float]]]:
    """arm -> its return against the members it trained on and against the member left out, each
    with 2 s.e. over the holdout runs (the leave-one-out table's last two columns)."""
    return {arm: {"members trained on": found[2], "the member left out": found[1]}
            for arm, found in left_out_returns(runs).items() if found is not None}


def render_figure(folder: Path, out: Path, more: Sequence[Path] = (), holdout: bool = False,
                  pool_sizes: Sequence[Path] = ()) -> Path:
    """One task's figure (``folder`` and every ``more`` folder hold that one task); with ``holdout``,
    ``folder`` holds one results folder per member left out; with ``pool_sizes``, ``folder`` and
    each of them are one task's runs against pools of different sizes."""
    if pool_sizes:
        tasks = pool_size_results([folder, *pool_sizes])
        return plot_grouped_points(pool_size_points(tasks), out, title=f"{tasks[0].task}: greedy return by pool size")
    if holdout:
        runs = holdout_folders(folder)
        return plot_grouped_points(holdout_points(runs), out, title=f"{runs[0][1].task}: leave one out")
    tasks = read_merged(folder, more)
    if len(tasks) != 1:
        raise VomError(f"{folder} holds {len(tasks)} tasks; give one task's results folder")
    task = tasks[0]
    return plot_grouped_points(eval_pool_points(task), out,
                               title=f"{task.task}: greedy return against pools met and not met in training")


def figure_arguments(args: argparse.Namespace) -> Path:
    if args.holdout and args.more:
        raise VomError("--holdout draws one folder of holdout runs; leave --with out")
    if args.pool_sizes and (args.more or args.holdout):
        raise VomError("--pool-size draws one task's folder per pool; leave --with and --holdout out")
    return render_figure(Path(args.folder), Path(args.out), [Path(m) for m in args.more], args.holdout,
                         [Path(p) for p in args.pool_sizes])

"""Pool size, tabled and drawn: one task's arms trained and played against pools of different sizes
(``vom run ... pool=thesis`` beside ``pool=many``), each arm's return and true-id accuracy per pool,
and the VAE's IICR (docs/generalisation.md's pool-size table).

Each folder is one run's own results, trained and evaluated against its pool; this module reads
their returns and identification and nothing else, so the table is the folders' own numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.evaluation.eval_pool_table import percent, plus_minus
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.results.read import TaskResults, read_task_results
from vom_torchrl.tasks import get_task


def pool_size_results(folders: Sequence[Path]) -> list[TaskResults]:
    """One task's results folder per pool, in the order given; refused unless they hold one task,
    each pool once."""
    tasks = []
    for folder in folders:
        if not (folder / "results.json").is_file():
            raise VomError(f"{folder} is not one task's results folder (it holds no results.json)")
        tasks.append(read_task_results(folder))
    names = {t.task for t in tasks}
    if len(names) != 1:
        raise VomError(f"pool sizes are compared on one task; these folders hold {', '.join(sorted(names))}")
    pools = [t.pool for t in tasks]
    if len(set(pools)) != len(pools):
        raise VomError(f"two folders hold runs against the same pool ({', '.join(pools)}): give each pool once")
    return tasks


def pool_label(task: TaskResults) -> str:
    """``pool`` with its member count, where it is a shipped pool of the task."""
    try:
        size = len(OpponentPool.shipped(get_task(task.task), task.pool))
    except VomError:  # a pool given by path: its name alone
        return f"`{task.pool}`"
    return f"`{task.pool}` ({size} members)"


def _true_id(task: TaskResults, arm: str) -> str:
    row = task.identification(arm, "true_id")
    return "" if row is None else percent(row["mean"], row["se"])


def _iicr(task: TaskResults) -> str | None:
    sample = task.iicr_against_agents()
    return None if sample is None else f"{task.pool} {plus_minus(sample['mean'], sample['two_se'], 3)}"


def pool_size_table(folders: Sequence[Path]) -> str:
    """One row per arm: its return against each pool (mean ± 2 s.e. over seeds), the change from the
    first pool to the last, and its true-id accuracy against each (± 1 s.e.)."""
    tasks = pool_size_results(folders)
    labels = [pool_label(t) for t in tasks]
    commits = ", ".join(dict.fromkeys(c[:7] for t in tasks for c in t.commits))
    lines = [f"**{tasks[0].task}**, by pool size (each arm trained and played against each pool; commit {commits})",
             "", "| arm | " + " | ".join(f"return against {label}" for label in labels)
             + f" | change, {tasks[0].pool} → {tasks[-1].pool} (2 s.e.) | "
             + " | ".join(f"true-id accuracy, {t.pool} (± 1 s.e.)" for t in tasks) + " |",
             "|---|" + "---:|" * (2 * len(tasks) + 1)]
    for arm in dict.fromkeys(a for t in tasks for a in t.arms):
        found = [mean_and_2se(t.returns(arm)) if t.returns(arm) else None for t in tasks]
        cells = ["not run" if f is None else plus_minus(*f) for f in found]
        first, last = found[0], found[-1]
        change = "" if first is None or last is None else (
            f"{last[0] - first[0]:+.2f} ± {(first[1] ** 2 + last[1] ** 2) ** 0.5:.2f}")
        lines.append(f"| {arm} | {' | '.join(cells)} | {change} | {' | '.join(_true_id(t, arm) for t in tasks)} |")
    iicr = [found for found in (_iicr(t) for t in tasks) if found]
    if iicr:
        lines += ["", f"IICR of the VAE (table 5.3's protocol, 2 s.e.): {'; '.join(iicr)}."]
    return "\n".join(lines) + "\n"


def pool_size_points(tasks: Sequence[TaskResults]) -> dict[str, dict[str, tuple[float, float]]]:
    """arm -> {each pool with its size -> its return there, mean and 2 s.e.}, of :func:`pool_size_results`."""
    labels = [pool_label(t).replace("`", "") for t in tasks]
    return {arm: {label: mean_and_2se(t.returns(arm)) for label, t in zip(labels, tasks) if t.returns(arm)}
            for arm in dict.fromkeys(a for t in tasks for a in t.arms)}

"""Leave one out, tabled: the folders of ``vom run ... holdout=K`` for every member K of one pool,
each arm's return against the member it never met beside its return against the members it
trained on (docs/generalisation.md's first table).

A holdout folder's ``results.json`` plays the left-out member as the eval pool ``POOL:K``; this
module reads that row from each folder and nothing else, so the table is the folders' own numbers.
"""

from __future__ import annotations

from pathlib import Path

from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.evaluation.eval_pool_table import plus_minus
from vom_torchrl.results.read import TaskResults, read_pipeline, read_task_results


def holdout_folders(folder: Path) -> list[tuple[int, TaskResults]]:
    """``folder``'s subfolders that each hold one task's results of a ``holdout`` run, by the member
    left out; refused unless they hold one task, each member at most once."""
    found = sorted(p for p in folder.iterdir() if (p / "results.json").is_file()) if folder.is_dir() else []
    if not found:
        raise VomError(f"{folder} holds no results folder of a holdout run (a subfolder with results.json)")
    runs: dict[int, TaskResults] = {}
    for part in found:
        held = read_pipeline(part).get("holdout")
        if not isinstance(held, int) or isinstance(held, bool):
            raise VomError(f"{part} is not a holdout run: its pipeline.yaml has holdout {held!r}")
        if held in runs:
            raise VomError(f"{runs[held].folder} and {part} both leave member {held} out: table them apart")
        runs[held] = read_task_results(part)
    tasks = {t.task for t in runs.values()}
    if len(tasks) != 1:
        raise VomError(f"{folder} holds holdout runs of {len(tasks)} tasks ({', '.join(sorted(tasks))}); give one")
    return sorted(runs.items())


def _left_out(task: TaskResults, member: int) -> dict:
    """The eval pool of the member ``task``'s run left out (``POOL:K``, one member, no switching)."""
    rows = [rows for name, rows in task.summary.get("eval_pools", {}).items()
            if name.endswith(f":{member}") and " " not in name]
    if len(rows) != 1:
        raise VomError(f"{task.folder} leaves member {member} out but its results.json has no game against it alone")
    return rows[0]


def left_out_returns(runs: list[tuple[int, TaskResults]]) -> dict[str, tuple[list[dict | None], tuple[float, float],
                                                                               tuple[float, float]] | None]:
    """arm -> (its row against each member left out, or None where it did not play it; the mean
    over the members and 2 s.e. over them; against the members trained on: the mean over the runs
    of each run's mean, 2 s.e. over the runs), or None for an arm that played no member left out."""
    found: dict[str, tuple[list[dict | None], tuple[float, float], tuple[float, float]] | None] = {}
    games = [_left_out(t, m) for m, t in runs]
    for arm in dict.fromkeys(a for _, t in runs for a in t.arms):
        rows = [game.get(arm) for game in games]
        played = [r["mean"] for r in rows if r is not None]
        trained = mean_and_2se([mean_and_2se(t.returns(arm))[0] for _, t in runs if t.returns(arm)])
        found[arm] = (rows, mean_and_2se(played), trained) if played else None
    return found


def holdout_table(folder: Path) -> str:
    """One row per arm: its return against each member left out (mean ± 2 s.e. over seeds), their
    mean with 2 s.e. over the members, and its return against the members it trained on."""
    runs = holdout_folders(folder)
    members = [m for m, _ in runs]
    commits = ", ".join(dict.fromkeys(c[:7] for _, t in runs for c in t.commits))
    lines = [f"**{runs[0][1].task}**, leave one out (`{folder.name}`: member {', '.join(map(str, members))} each "
             f"left out of one run's training and played alone after it; commit {commits})", "",
             "| arm | " + " | ".join(f"member {m} left out" for m in members)
             + " | mean over the members left out (± 2 s.e.) | against the members trained on |",
             "|---|" + "---:|" * (len(members) + 2)]
    for arm, found in left_out_returns(runs).items():
        if found is None:
            lines.append(f"| {arm} | not played: it reads its own pool's member ids |" + " |" * (len(members) + 1))
            continue
        rows, over, trained = found
        cells = ["" if r is None else plus_minus(r["mean"], r["two_se"]) for r in rows]
        members_played = sum(r is not None for r in rows)
        mean = plus_minus(*over) if members_played > 1 else f"{over[0]:.2f} (one member: no error over members)"
        lines.append(f"| {arm} | {' | '.join(cells)} | {mean} | {trained[0]:.2f} |")
    return "\n".join(lines) + "\n"

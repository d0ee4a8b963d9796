"""The thesis tables, generated from committed results folders (:mod:`.read`).

Per task: every arm's final greedy return (mean ± 2 s.e. over learner seeds), its share of the
*available gap* (oracle-id − NOM: what knowing the opponent gives on this pool), the IICR of
table 5.3 and, per inference arm, table 5.4's agreement with the embedding network's k-means
cluster beside the accuracy against the true member id (mean ± 1 s.e.).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.evaluation.eval_pool_table import eval_pool_table, percent, plus_minus
from vom_torchrl.evaluation.metrics import gap, gap_is_open, gap_share
from vom_torchrl.results.cross_play import is_cross_play, render_cross_play
from vom_torchrl.results.holdout import holdout_table
from vom_torchrl.results.pool_size import pool_size_table
from vom_torchrl.results.read import TaskResults, read_task_results
from vom_torchrl.tasks import TASKS

#: the ceiling and floor the available gap is measured between
CEILING, FLOOR = "oracle_id", "nom"


def task_folders(folder: Path) -> list[Path]:
    """``folder`` itself if it is one task's results, else its task subfolders in the registry's order."""
    if (folder / "results.json").is_file():
        return [folder]
    if not folder.is_dir():
        raise VomError(f"results folder not found: {folder}")
    found = [folder / t for t in TASKS if (folder / t).is_dir()]
    if not found:
        raise VomError(f"{folder} holds neither results.json nor a task folder ({', '.join(TASKS)})")
    return found


def _refuse_mixed(tasks: list[TaskResults], allow_mixed_commits: bool) -> None:
    """A task whose runs came from more than one commit is refused unless ``allow_mixed_commits``."""
    for task in tasks:
        if len(task.commits) > 1 and not allow_mixed_commits:
            made = "; ".join(f"{c[:12]}: {', '.join(runs)}" for c, runs in task.commits.items())
            raise VomError(f"{task.folder}: its runs came from {len(task.commits)} commits ({made}); "
                           "pass --allow-mixed-commits to table them anyway")


def label(arm: str) -> str:
    """How the tables name an arm that bounds the gap."""
    return {"oracle_id": "oracle-id", "nom": "NOM", "tom": "TOM"}.get(arm, arm)


def available_gap(task: TaskResults, ceiling: str = CEILING) -> tuple[float, float] | None:
    """``ceiling`` (oracle-id) − NOM and two standard errors of that difference; None without both arms."""
    if not task.returns(ceiling) or not task.returns(FLOOR):
        return None
    return gap(mean_and_2se(task.returns(FLOOR)), mean_and_2se(task.returns(ceiling)))


def gap_sentence(task: TaskResults, ceiling: str = CEILING) -> str:
    found = available_gap(task, ceiling)
    if found is None:
        return f"No available gap measured: the folder lacks the {ceiling} or the nom arm."
    name = "Available gap" if ceiling == CEILING else "Gap"
    said = f"{name} ({label(ceiling)} − NOM): {found[0]:+.2f} ± {found[1]:.2f} (2 s.e.)"
    if gap_is_open(found):
        return said + "."
    if found[1] == 0:
        return said + ": one seed per arm, so its error is unknown and no share is given."
    if found[0] < -found[1]:
        return said + (f": {label(ceiling)} is below NOM by more than two standard errors, so on this pool "
                       "there is no gap to close and no share is given.")
    return said + (f": {label(ceiling)} is within two standard errors of NOM, so on this pool no opponent model "
                   "has a measured gap to close.")


def share(task: TaskResults, arm: str, ceiling: str = CEILING) -> float | None:
    """``arm``'s share of the gap NOM → ``ceiling`` (:func:`gap_share`); None without both ends or an
    open gap."""
    if not task.returns(ceiling) or not task.returns(FLOOR):
        return None
    return gap_share(mean_and_2se(task.returns(arm))[0], mean_and_2se(task.returns(FLOOR)),
                     mean_and_2se(task.returns(ceiling)))


def _identification(task: TaskResults, arm: str, key: str | None) -> str:
    row = task.identification(arm, key)
    return "" if row is None else percent(row["mean"], row["se"])


def task_table(task: TaskResults, ceiling: str = CEILING) -> str:
    seeds = sorted({r.seed for r in task.runs})
    per_arm = {arm: sorted(r.seed for r in task.runs if r.arm == arm) for arm in task.arms}
    fewer = {arm: got for arm, got in per_arm.items() if got != seeds}
    commits = ", ".join(c[:7] if "+" not in c else c[:7] + "+dirty" for c in task.commits)
    head = f"**{task.task}** (pool `{task.pool}`, learner seeds {seeds}"
    kernels = f", {' and '.join(task.kernels)} kernels" if task.kernels else ""
    head += "".join(f"; {arm} {got}" for arm, got in fewer.items()) + f", commit {commits}{kernels}). "
    head += gap_sentence(task, ceiling)
    lines = [head, "",
             f"| arm | variant | final greedy return (mean ± 2 s.e.) | per seed | share of NOM → {label(ceiling)} | "
             "agreement with the embedding's k-means cluster (table 5.4, ± 1 s.e.) | true-id accuracy (± 1 s.e.) |",
             "|---|---|---:|---|---:|---:|---:|"]
    for arm in task.arms:
        values = task.returns(arm)
        variant = next(r.variant for r in task.runs if r.arm == arm)
        part = share(task, arm, ceiling)
        per_seed = " / ".join(f"{v:.2f}" for v in values)
        lines.append(f"| {arm} | {variant} | {plus_minus(*mean_and_2se(values))} | {per_seed} "
                     f"| {'' if part is None else f'{part:.0%}'} | {_identification(task, arm, None)} "
                     f"| {_identification(task, arm, 'true_id')} |")
    sample = task.iicr_against_agents()
    if sample is not None:
        lines += ["", f"IICR of the VAE (table 5.3's protocol: last-step sample against the trained agents): "
                  f"{plus_minus(sample['mean'], sample['two_se'], 3)} (2 s.e.)."]
    lines += ["", f"Command: `{task.command}`"]
    played = [eval_pool_table(name, rows, task.arms, "after training; the run's eval_pools game files")
              for name, rows in task.summary.get("eval_pools", {}).items()]
    return "\n".join([*lines, *(["", *played] if played else [])]).rstrip("\n") + "\n"


def _arm_cell(task: TaskResults, arm: str) -> str:
    """An arm's return (mean ± 2 s.e.), with its share of the available gap where there is one."""
    part = share(task, arm)
    return plus_minus(*mean_and_2se(task.returns(arm))) + ("" if part is None else f" ({part:.0%})")


def summary_table(tasks: list[TaskResults]) -> str:
    """One row per task: the floor, the ceiling, the gap, and TOM and the best inference arm with
    their shares of the gap (the README's). The best inference arm is the one with the largest
    share, or, on a task with no gap, the highest return."""
    lines = ["| task | NOM | oracle-id | available gap (2 s.e.) | TOM (share of the gap) "
             "| best inference arm (share of the gap) |",
             "|---|---:|---:|---:|---:|---:|"]
    for task in tasks:
        found = available_gap(task)
        cells = [plus_minus(*mean_and_2se(task.returns(a))) if task.returns(a) else "" for a in (FLOOR, CEILING)]
        gap_cell = "" if found is None else f"{found[0]:+.2f} ± {found[1]:.2f}" + (
            "" if gap_is_open(found) else " (none)")
        tom = _arm_cell(task, "tom") if task.returns("tom") else ""
        inference = [a for a in task.arms if a.startswith("inference") and task.returns(a)]
        best = max(inference, key=lambda a: (share(task, a) or 0.0, mean_and_2se(task.returns(a))[0]), default=None)
        lines.append(f"| {task.task} | {cells[0]} | {cells[1]} | {gap_cell} | {tom} "
                     f"| {'' if best is None else f'{best}: {_arm_cell(task, best)}'} |")
    return "\n".join(lines) + "\n"


def _more_seeds(base: TaskResults, extra: TaskResults, arm: str) -> None:
    """Refuses ``extra``'s runs of ``arm`` unless they are more seeds of ``base``'s experiment: other
    seeds, the same settings."""
    ours = {r.seed: r for r in base.runs if r.arm == arm}
    theirs = [r for r in extra.runs if r.arm == arm]
    twice = sorted(r.seed for r in theirs if r.seed in ours)
    if twice:
        raise VomError(f"{base.folder} and {extra.folder} both hold arm {arm} at seed(s) "
                       f"{', '.join(map(str, twice))}: table them apart")
    first = next(iter(ours.values())).settings
    for run in theirs:
        changed = sorted(k for k in first.keys() | run.settings.keys() if first.get(k) != run.settings.get(k))
        if changed:
            raise VomError(f"arm {arm} in {base.folder} and {extra.folder} differs in {', '.join(changed)}, not only "
                           "in its seeds: table them apart")


def _pooled(first: dict[str, Any], second: dict[str, Any], values: str, spread: str) -> dict[str, Any]:
    """Two folders' rows of one measure (a mean and its ``spread`` over the ``values`` list), as one
    row over both lists; ``spread`` is ``two_se`` or ``se``."""
    pooled = [*first[values], *second[values]]
    mean, two_se = mean_and_2se(pooled)
    return {**first, values: pooled, "mean": mean, spread: two_se if spread == "two_se" else two_se / 2}


def _pooled_identification(first: dict[str, Any], second: dict[str, Any]) -> dict[str, Any]:
    """One inference arm's table 5.4 row over the seeds of two folders: agreement (where the arm has
    an embedding network to agree with), true-id accuracy, and the KLs weighted by seeds."""
    true_id = _pooled(first["true_id"], second["true_id"], "per_seed", "se")
    if "mean" not in first:
        return {**first, "per_seed": [*first["per_seed"], *second["per_seed"]], "true_id": true_id}
    n, m = len(first["per_seed"]), len(second["per_seed"])
    return {**_pooled(first, second, "per_seed", "se"), "true_id": true_id,
            **{kl: (n * first[kl] + m * second[kl]) / (n + m) for kl in ("kl_replay", "kl_fresh")}}


def _merged_iicr(base: TaskResults, extra: TaskResults) -> dict[str, Any]:
    """Table 5.3's rows: pooled per embedding kind where the two folders trained models of other
    seeds (more seeds of one experiment); else, for the same models, ``extra``'s measures where it
    has them and ``base``'s for the rest (the IICR against the trained agents is measured in the
    folder that trained TOM)."""
    def models(task: TaskResults, kind: str) -> set[str]:
        return {r.opponent_model for r in task.runs if r.opponent_model and r.opponent_model.startswith(f"{kind}-")}

    iicr = dict(base.summary["iicr"])
    for kind, row in extra.summary["iicr"].items():
        ours = models(base, kind)
        if kind not in iicr or not ours or not ours.isdisjoint(models(extra, kind)):  # the same models
            iicr[kind] = {**iicr.get(kind, {}), **row}  # base's IICR against its agents stays where extra has none
            continue
        pooled = {**iicr[kind], "models": iicr[kind]["models"] + row["models"],
                  "held_out": _pooled(iicr[kind]["held_out"], row["held_out"], "per_model", "two_se")}
        for against in ("against_agent_sample", "against_agent_mean"):
            if against in iicr[kind] and against in row:
                pooled[against] = _pooled(iicr[kind][against], row[against], "per_seed", "two_se")
        iicr[kind] = pooled
    return iicr


def _merged_eval_pools(base: TaskResults, extra: TaskResults) -> dict[str, Any]:
    """The pools played after training, by either folder: ``extra``'s arms join ``base``'s under a
    pool both played; an arm both played there is refused (its game rows hold no seeds to pool)."""
    pools = {name: dict(rows) for name, rows in base.summary.get("eval_pools", {}).items()}
    for name, rows in extra.summary.get("eval_pools", {}).items():
        twice = sorted(set(rows) & set(pools.get(name, {})))
        if twice:
            raise VomError(f"{base.folder} and {extra.folder} both played {', '.join(twice)} against "
                           f"{name!r} after training: table them apart")
        pools.setdefault(name, {}).update(rows)
    return {"eval_pools": pools} if pools else {}


def merged(base: TaskResults, extra: TaskResults) -> TaskResults:
    """``base`` with the runs of ``extra``, another folder of the same task and pool: more arms run
    later, at another commit (the tables then read the ceiling of one and the arms of the other), or
    more seeds of its arms, with the same settings (their returns, identification and IICR pooled)."""
    if (extra.task, extra.pool) != (base.task, base.pool):
        raise VomError(f"{extra.folder} holds {extra.task} against pool {extra.pool!r}; {base.folder} holds "
                       f"{base.task} against {base.pool!r}: only folders of one task and pool are tabled together")
    for arm in extra.arms:
        if arm in base.arms:
            _more_seeds(base, extra, arm)
    identification = dict(base.summary["identification"])
    for arm, row in extra.summary["identification"].items():
        shared = arm in base.arms and arm in extra.arms and arm in identification
        identification[arm] = _pooled_identification(identification[arm], row) if shared else row
    summary = {**base.summary, "identification": identification, "iicr": _merged_iicr(base, extra),
               **_merged_eval_pools(base, extra)}
    return replace(base, arms=[*base.arms, *(a for a in extra.arms if a not in base.arms)],
                   runs=[*base.runs, *extra.runs], summary=summary, command=f"{base.command}`; `{extra.command}")


def read_merged(folder: Path, more: Sequence[Path] = ()) -> list[TaskResults]:
    """``folder``'s tasks, each with the arms of the same task in ``more``'s folders, in order (:func:`merged`)."""
    tasks = [read_task_results(f) for f in task_folders(folder)]
    for other in more:
        extra = {t.task: t for t in (read_task_results(f) for f in task_folders(other))}
        tasks = [merged(t, extra[t.task]) if t.task in extra else t for t in tasks]
    return tasks


def render_arguments(args: argparse.Namespace) -> str:
    if args.pool_sizes:
        if args.summary or args.more or args.holdout:
            raise VomError("--pool-size tables one task's folder per pool; leave --summary, --with and --holdout out")
        return pool_size_table([Path(args.folder), *map(Path, args.pool_sizes)])
    if args.holdout:
        if args.summary or args.more:
            raise VomError("--holdout tables one folder of holdout runs; leave --summary and --with out")
        return holdout_table(Path(args.folder))
    return render(Path(args.folder), args.summary, args.allow_mixed_commits, [Path(m) for m in args.more],
                  args.ceiling)


def render(folder: Path, summary: bool = False, allow_mixed_commits: bool = False, more: Sequence[Path] = (),
           ceiling: str = CEILING) -> str:
    """What ``vom results table`` prints; the docs' generated blocks hold exactly this. ``more``:
    folders whose tasks add their arms to the same tasks of ``folder``, in order (:func:`merged`). ``ceiling``:
    the arm the gap's shares are measured to (the quick default's is TOM, which has no oracle-id arm).
    A folder of cross-play matrices (``results/pools``) prints those."""
    if is_cross_play(folder) or (folder.is_dir() and any(is_cross_play(p) for p in folder.iterdir())):
        return render_cross_play(folder)
    tasks = read_merged(folder, more)
    _refuse_mixed(tasks, allow_mixed_commits)
    if summary and ceiling != CEILING:
        raise VomError("--summary reads the thesis's ceiling, oracle_id; leave --ceiling out")
    text = summary_table(tasks) if summary else "\n".join(task_table(t, ceiling) for t in tasks)
    mixed = [t for t in tasks if len(t.commits) > 1]
    if mixed:
        text += "\n" + "".join(f"Accepted with --allow-mixed-commits: {t.folder} holds runs of "
                               f"{len(t.commits)} commits.\n" for t in mixed)
    return text

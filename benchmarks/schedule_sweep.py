"""The data-rich schedule sweep of the speed issue: write its sweep file, then read its trials back.

Updates per frame {1/2, 1/8, 1/50, 1/100} x batch {100, 256, 1024} x sub-environments {10, 100},
and beside them the quick default's own schedule (read from ``recipes/run_quick.yaml``, so the
default is measured against the grid at the same budget), for every arm given, on the quick
default's networks, each cell run for the same wall clock: it stops at ``train.time_limit_s``
seconds of training (evaluation left out) and is evaluated there. Its frame budget, an upper
bound that also spaces its evaluations, is ``margin x budget / (seconds per frame + updates per
frame x seconds per update)``, from the costs measured by
``benchmarks/train_throughput.py`` (the options below). Every run logs ``timers/wall_clock_s``
and ``timers/eval_s`` beside its evaluations, so ``report`` reads each cell's greedy return where
its training wall clock first reaches the budget and plots return against training wall clock.

    python benchmarks/schedule_sweep.py write --task speaker_listener --arms nom tom inference \
        --out runs/schedule/speaker_listener.yaml
    vom sweep runs/schedule/speaker_listener.yaml            # resumable, hours on 2 cores
    python benchmarks/schedule_sweep.py report runs/schedule/speaker_listener --budget 150

``--schedules`` keeps some cells only (e.g. the quick default's, to add it to a sweep written
without it: a sweep folder holds one space, so that is a second folder, and ``report`` reads
several folders as one table).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from omegaconf import OmegaConf

from vom_torchrl.training.logger import metric_series

QUICK_RECIPE = Path(__file__).resolve().parents[1] / "vom_torchrl" / "recipes" / "run_quick.yaml"

RATIOS = {"1/2": 2, "1/8": 8, "1/50": 50, "1/100": 100}  # frames per update
BATCHES = (100, 256, 1024)
ENVS = (10, 100)


def cell(frames_per_update: int, batch: int, envs: int, args: argparse.Namespace) -> dict[str, float]:
    """The ``train.*`` keys of one cell: a batch of whole env steps holding a whole number of updates."""
    steps = math.lcm(envs, frames_per_update) // envs  # env steps per batch
    frames_per_batch = max(envs * steps, 250 if envs == 10 else 2500)
    frames_per_batch -= frames_per_batch % math.lcm(envs, frames_per_update)
    seconds_per_frame = 1 / args.frames_per_second[ENVS.index(envs)] + (
        1 / frames_per_update / args.updates_per_second[BATCHES.index(batch)])
    total = int(args.budget * args.margin / seconds_per_frame)
    total = max(frames_per_batch * 4, total - total % frames_per_batch)
    return {"train.num_envs": envs, "train.frames_per_batch": frames_per_batch,
            "train.updates_per_batch": frames_per_batch // frames_per_update, "train.batch_size": batch,
            "train.total_frames": total, "train.time_limit_s": args.budget,
            "train.replay_capacity": min(total, 1_000_000),
            "train.warmup_frames": min(2_500, total // 10),
            "train.eval_every": max(frames_per_batch, total // 12 - (total // 12) % frames_per_batch),
            "train.checkpoint_every": max(frames_per_batch, total // 4 - (total // 4) % frames_per_batch)}


def quick_default() -> tuple[int, int, int]:
    """(frames per update, batch, sub-environments) of the quick default, from its recipe."""
    train = OmegaConf.load(QUICK_RECIPE).train
    return train.frames_per_batch // train.updates_per_batch, train.batch_size, train.num_envs


def schedule_cells(args: argparse.Namespace) -> dict[str, dict[str, float]]:
    """Every cell by its label: the grid, then the quick default's; ``--schedules`` keeps some."""
    cells = {f"{ratio} b{batch} n{envs}": (fpu, batch, envs)
             for ratio, fpu in RATIOS.items() for batch in BATCHES for envs in ENVS}
    fpu, batch, envs = quick_default()
    cells.setdefault(f"1/{fpu} b{batch} n{envs}", (fpu, batch, envs))
    unknown = sorted(set(args.schedules or ()) - set(cells))
    if unknown:
        print(f"unknown schedules {unknown}: the cells are {sorted(cells)}", file=sys.stderr)
        raise SystemExit(2)
    return {label: cell(*cells[label], args) for label in cells if not args.schedules or label in args.schedules}


def write(args: argparse.Namespace) -> None:
    cells = schedule_cells(args)
    sweep = {"recipe": None, "overrides": [f"task={args.task}", f"seeds={json.dumps(args.seeds)}"],
             "out": str(Path(args.out).with_suffix("")), "method": "grid", "parallel_trials": 2,
             "objective_arm": None, "share_stages": True,
             "space": {"arms": [[arm] for arm in args.arms], "schedule": cells}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(sweep, indent=1))  # JSON is YAML
    print(f"wrote {args.out}: {len(args.arms) * len(cells)} trials of about {args.budget:.0f} s each")


def report(args: argparse.Namespace) -> None:
    """Each (arm, cell): the greedy return of the first evaluation at or past ``budget`` training
    seconds (a run stopped by its time limit is evaluated there; one that ran out of frames first,
    its last), the mean over seeds: a table with a row per schedule and a column per arm, and
    return against training wall clock."""
    rows = [(Path(folder), r) for folder in args.sweeps
            for r in csv.DictReader((Path(folder) / "trials.csv").open()) if r["status"] == "ok"]
    table, curves = [], {}
    for folder, row in rows:
        arm = json.loads(row["arms"])[0]
        returns, ends = [], []
        for run in sorted((folder / "trials" / row["id"] / "arms").glob(f"{arm}-s*")):
            metrics = run / "metrics.csv"
            frames, values = metric_series(metrics, "eval/return_mean")
            clock = dict(zip(*metric_series(metrics, "timers/wall_clock_s")))
            spent = dict(zip(*metric_series(metrics, "timers/eval_s")))
            seconds = [clock.get(f, 0.0) - spent.get(f, 0.0) for f in frames]
            curves.setdefault((arm, row["schedule"]), []).append((seconds, values))
            reading = next((i for i, s in enumerate(seconds) if s >= args.budget), len(seconds) - 1)
            returns.append(values[reading])
            ends.append(seconds[reading])
        table.append((arm, row["schedule"], sum(returns) / len(returns), max(ends)))
    arms = list(dict.fromkeys(arm for arm, *_ in table))  # the sweep's order
    order = list(dict.fromkeys(schedule for _, schedule, *_ in table))  # the grid's, then the extra cells
    cells = {(arm, schedule): (value, end) for arm, schedule, value, end in table}
    best = {arm: max(v for (a, _), (v, _) in cells.items() if a == arm) for arm in arms}
    print(f"Greedy return at {args.budget:.0f} training s (mean over seeds; best per arm in bold; "
          f"* read later, at the training s given, the run's first evaluation after its budget; "
          "- no finished trial)\n")
    print("| updates per frame, batch, sub-envs | " + " | ".join(arms) + " |")
    print("|---|" + "---:|" * len(arms))
    for schedule in order:
        row = []
        for arm in arms:
            if (arm, schedule) not in cells:
                row.append("-")
                continue
            value, end = cells[(arm, schedule)]
            text = f"**{value:.2f}**" if value == best[arm] else f"{value:.2f}"
            row.append(text + (f" *{end:.0f} s" if end > args.budget * 1.05 else ""))
        print(f"| {schedule} | " + " | ".join(row) + " |")
    panels = sorted(arms)
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False)
    for ax, arm in zip(axes[0], panels):
        top = sorted((t for t in table if t[0] == arm), key=lambda t: -t[2])[:args.top]
        for i, (_, schedule, _, _) in enumerate(top):
            for j, (seconds, values) in enumerate(curves[(arm, schedule)]):
                ax.plot(seconds, values, color=f"C{i}", linewidth=1.5, label=schedule if j == 0 else None)
        # the first evaluations (before any learning) would squash the curves being compared
        late = [v for _, schedule, _, _ in top for seconds, values in curves[(arm, schedule)]
                for s, v in zip(seconds, values) if s >= args.budget / 10]
        if late:
            ax.set_ylim(min(late) - 1, max(late) + 1)
        ax.axvline(args.budget, color="0.5", linestyle="--", linewidth=1)
        ax.set(title=f"{arm}: the {len(top)} best schedules", xlabel="training wall clock (s)",
               ylabel="greedy episode return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.figure, dpi=120)
    print(f"wrote {args.figure}")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("write", help="write the sweep file")
    w.add_argument("--task", default="speaker_listener")
    w.add_argument("--arms", nargs="+", default=["nom", "tom", "inference"])
    w.add_argument("--seeds", type=int, nargs="+", default=[0])
    w.add_argument("--budget", type=float, default=150.0, help="seconds of training per cell")
    w.add_argument("--margin", type=float, default=1.5, help="frames for this many budgets, so every cell reaches it")
    # quick-size costs on 2 idle cores (docs/performance.md): the loop's frames/s without updates
    # at 10 and 100 sub-environments, update-only updates/s at batch 100, 256, 1024
    w.add_argument("--frames-per-second", type=float, nargs=2, default=[2_100.0, 15_000.0])
    w.add_argument("--updates-per-second", type=float, nargs=3, default=[230.0, 185.0, 70.0])
    w.add_argument("--schedules", nargs="+", help="only these cells, by label (e.g. '1/20 b256 n100')")
    w.add_argument("--out", default="runs/schedule/speaker_listener.yaml")
    r = sub.add_parser("report", help="the table and figure of a finished (or partial) sweep")
    r.add_argument("sweeps", nargs="+", help="the sweeps' folders (their out), read as one table")
    r.add_argument("--budget", type=float, default=150.0)
    r.add_argument("--top", type=int, default=4, help="schedules per arm in the figure")
    r.add_argument("--figure", default="docs/figures/schedule_sweep.png")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    write(args) if args.command == "write" else report(args)


if __name__ == "__main__":
    main()

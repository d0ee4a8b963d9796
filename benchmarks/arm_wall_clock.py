"""Each arm's training wall clock in committed results folders, beside a baseline arm's.

Issue 24's bar for the inference arm is a run of at most 1.5 times the wall clock of a NOM run of
the same recipe, on one machine in one sitting. A `vom run` writes each arm's own wall clock into
its ``result.json`` (the training run, warm start included; the dataset and embedding-network
stages it shares with the other arms are not in it), so a folder whose arms ran in one call, two at
a time, holds that paired measure. This script tables it, so that the ratio the docs quote is read
from the committed files rather than typed:

    python benchmarks/arm_wall_clock.py results/thesis_tuned_update_every/speaker_listener \\
        --out results/benchmarks/arm_wall_clock/DATE_speaker_listener_thesis_tuned.md
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark_machine import script_exit, write_result
from vom_torchrl.errors import VomError
from vom_torchrl.results.read import read_task_results


def wall_clocks(folder: Path) -> dict[str, list[float]]:
    """Arm name (in the pipeline's order) -> the wall clock of each of its runs, seconds: the runs
    as ``vom results table`` reads and checks them, each ``result.json``'s ``wall_clock_s``."""
    results = read_task_results(folder)
    clocks: dict[str, list[float]] = {arm: [] for arm in results.arms}
    for run in sorted(results.runs, key=lambda r: r.seed):
        if run.wall_clock_s is None:
            raise VomError(f"run result manifest {folder / 'arms' / f'{run.arm}-s{run.seed}' / 'result.json'} "
                           "lacks wall_clock_s")
        clocks.setdefault(run.arm, []).append(run.wall_clock_s)
    return clocks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", type=Path, nargs="+", help="committed results folders (vom results collect)")
    parser.add_argument("--baseline", default="nom", help="the arm every ratio is taken to (default nom)")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    rows = [f"| folder | arm | runs | wall clock per run, mean (min to max), s | mean / {args.baseline}'s mean |",
            "|---|---|---:|---:|---:|"]
    for folder in args.folders:
        clocks = wall_clocks(folder)
        if args.baseline not in clocks:
            raise VomError(f"{folder} holds no {args.baseline!r} arm to take the ratios to (arms: {', '.join(clocks)})")
        base = sum(clocks[args.baseline]) / len(clocks[args.baseline])
        for arm, values in clocks.items():
            mean = sum(values) / len(values)
            rows.append(f"| {folder} | {arm} | {len(values)} | {mean:.0f} ({min(values):.0f} to {max(values):.0f}) "
                        f"| {mean / base:.2f} |")
    write_result(args.out, "Each arm's training wall clock (`result.json`'s `wall_clock_s`: the run with its warm "
                 "start, not the shared dataset and embedding-network stages), runs two at a time as `vom run` "
                 "started them; a ratio is read within one folder, whose arms ran in one call.", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(script_exit(main))

"""What a pipeline pays to start its workers: forked from one server (``forkserver``, the local
executor's way) beside a fresh interpreter each (``spawn``, its way before).

A worker of the local executor must import torch, torchrl and the library before its first step:
several seconds, paid by every worker of every pipeline when each is a fresh interpreter. Forked
from a server that imported them once, a worker starts in milliseconds; the server is started by
the driver's first pool and serves the later ones. The pipeline timed is the quick default cut to
a tiny budget (two arms, one seed, a few hundred frames), so that start-up is most of its wall
clock, as in the test suite's pipelines. Each round runs it once under each start method, taking
turns, each in a fresh folder; the first forkserver round pays the server's start.

Example::

    python benchmarks/pipeline_workers.py --rounds 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from benchmark_machine import write_result

from vom_torchrl.pipeline.config import pipeline_config
from vom_torchrl.pipeline.executors import EXECUTORS
from vom_torchrl.pipeline.executors.local import LocalExecutor
from vom_torchrl.pipeline.run import run_pipeline

#: the quick default, its budget cut so that a pipeline takes seconds; every stage still runs
TINY = ["arms=[nom,tom]", "seeds=[0]", "jobs=2", "progress=false", "dataset_episodes=8", "opponent_model.steps=20",
        "identification_episodes=20", "iicr_episodes=12", "train.total_frames=500", "train.frames_per_batch=100",
        "train.num_envs=10", "train.warmup_frames=100", "train.eval_every=500", "train.eval_episodes=4",
        "train.checkpoint_every=500"]


@EXECUTORS.register("local_spawn")
class SpawnExecutor(LocalExecutor):
    """The local executor with a fresh interpreter for every worker."""

    start_method = "spawn"


def time_pipeline(executor: str, folder: Path) -> tuple[float, dict]:
    """Seconds of one tiny pipeline run on ``executor`` in ``folder``, and what its report says
    but the wall clock."""
    config = pipeline_config(None, [*TINY, f"executor={executor}", f"out={folder}"])
    started = time.perf_counter()
    run_pipeline(config)
    seconds = time.perf_counter() - started
    results = json.loads((folder / "results.json").read_text())
    return seconds, {k: v for k, v in results.items() if k != "wall_clock_s"}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, help="also write the result to this markdown file")
    args = parser.parse_args(argv)
    seconds: dict[str, list[float]] = {"local_spawn": [], "local": []}
    reports = []
    with tempfile.TemporaryDirectory() as scratch:
        for round_ in range(args.rounds):
            for executor, times in seconds.items():
                wall, report = time_pipeline(executor, Path(scratch) / f"{executor}-{round_}")
                times.append(wall)
                reports.append(report)
                print(f"round {round_} {executor}: {wall:.1f} s", file=sys.stderr, flush=True)
    spawn, fork = seconds["local_spawn"], seconds["local"]
    ratios = [f / s for f, s in zip(fork, spawn)]
    rows = ["| round | spawn (s) | forkserver (s) | forkserver / spawn |", "|---:|---:|---:|---:|",
            *(f"| {i} | {s:.1f} | {f:.1f} | {f / s:.2f} |" for i, (s, f) in enumerate(zip(spawn, fork)))]
    first = 1 if len(ratios) > 1 else 0  # round 0 pays the server's start: left out where later rounds exist
    write_result(args.out, "A tiny pipeline (two arms, one seed, two workers) per start method, taking turns; "
                           "round 0's forkserver run starts the server. Every run's report, its wall clock "
                           "aside, must be the same.", rows)
    same = all(r == reports[0] for r in reports)
    print(f"summary: forkserver/spawn={statistics.median(ratios[first:]):.2f} (median of rounds {first}"
          f"-{len(ratios) - 1}) first_round={ratios[0]:.2f} same_numbers={'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

"""Frames per second of the learner's env, set beside the bare mpe2 simulator.

One frame is one step of one sub-environment. For each task, backend and number of
sub-environments this script times two loops:

* **learner view**: the env of :func:`vom_torchrl.envs.make_env` (opponent pool and
  ``OpponentSampling`` transform included), driven as TorchRL's collectors drive it: random
  one-hot learner actions from ``env.rand_action`` and ``env.step_and_maybe_reset``, so the
  auto-reset every 25 steps and the per-episode opponent draw are part of the cost. On mpe2 it
  is timed twice in the same run: batched as ``--mpe2-batching`` says (default ``vector``, the
  library's ``BatchedMpe2Env``) and as ``--compare-batching`` says (default ``serial``, TorchRL's
  ``SerialEnv`` of ``PettingZooWrapper``, the env ``vector`` replaced and matches number for number);
* **raw mpe2**: no TorchRL at all, a plain Python loop over ``num_envs`` PettingZoo
  ``parallel_env(get_task(task))`` instances, every agent acting with random one-hot numpy actions and each
  env reset when its episode is truncated. This is the floor cost of the simulator.

The ratio (learner view / raw mpe2 at the same ``num_envs``) tells how much the TorchRL
wrapping, batching and scripted opponents cost above that floor, and how far VMAS's native
batching gets past it. Building the envs is timed separately and excluded from the rates; each
loop is warmed up first and every timed run covers a whole number of episodes (at least two).

Example::

    python benchmarks/env_throughput.py --tasks spread --backends mpe2 vmas --num-envs 1 16 256
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from benchmark_machine import add_task_arguments, machine_prefix

from vom_torchrl.envs.make_env import BATCHING, make_env
from vom_torchrl.envs.mpe2_scenarios import parallel_env
from vom_torchrl.tasks import TASKS, get_task


@dataclass(frozen=True)
class Timing:
    """A timed loop: its build time and its frames per second (or why it failed)."""

    build_s: float = math.nan
    fps: float = math.nan
    error: str | None = None


@dataclass(frozen=True)
class Row:
    """One line of the table."""

    task: str
    backend: str
    num_envs: int
    learner: Timing
    raw: Timing
    compare: Timing | None = None


def cell_steps(task: str, num_envs: int, steps: int, max_frames: int) -> int:
    """Batched steps of one cell: ``steps``, at most ``max_frames`` frames, in whole episodes (two at least)."""
    episode = get_task(task).episode_length
    wanted = min(steps, max_frames // num_envs)
    return max(2, math.ceil(wanted / episode)) * episode


# --------------------------------------------------------------------------------- learner view
def time_learner_view(
    task: str, backend: str, num_envs: int, steps: int, warmup: int, seed: int, batching: str, device: str = "cpu"
) -> Timing:
    """Build the learner's env, then time ``steps`` collector-style steps with auto-reset. VMAS runs
    on ``device`` (mpe2 always on the CPU); a GPU's queue is drained before the clock is read."""
    device = device if backend == "vmas" else "cpu"
    start = time.perf_counter()
    env = make_env(task, backend=backend, num_envs=num_envs, seed=seed, batching=batching, device=device)
    build_s = time.perf_counter() - start
    try:
        td = env.reset()
        for _ in range(warmup):
            _, td = env.step_and_maybe_reset(env.rand_action(td))
        start = time.perf_counter()
        for _ in range(steps):
            _, td = env.step_and_maybe_reset(env.rand_action(td))
        if torch.device(device).type == "cuda":
            torch.cuda.synchronize()
        elapsed = time.perf_counter() - start
    finally:
        env.close()
    return Timing(build_s, steps * num_envs / elapsed)


# ------------------------------------------------------------------------------------- raw mpe2
class RandomOneHot:
    """Random one-hot numpy actions for every agent of a task (one-hot per action head)."""

    def __init__(self, task: str, seed: int) -> None:
        spec = get_task(task)
        self.heads = {spec.learner: spec.learner_action_heads}
        self.heads.update({name: spec.opponent_action_heads for name in spec.opponents})
        self.eyes = {h: np.eye(h, dtype=np.float32) for heads in self.heads.values() for h in heads}
        self.rng = np.random.default_rng(seed)

    def __call__(self, agents: Sequence[str]) -> dict[str, np.ndarray]:
        return {agent: self._one(self.heads[agent]) for agent in agents}

    def _one(self, heads: tuple[int, ...]) -> np.ndarray:
        parts = [self.eyes[h][self.rng.integers(h)] for h in heads]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


def step_raw(env: Any, actions: RandomOneHot) -> None:
    """One step of one PettingZoo env; a reset when its episode has ended."""
    _, _, terminated, truncated, _ = env.step(actions(env.agents))
    if not env.agents or any(terminated.values()) or any(truncated.values()):
        env.reset()


def time_raw_mpe2(task: str, num_envs: int, steps: int, warmup: int, seed: int) -> Timing:
    """Build ``num_envs`` bare mpe2 envs, then time ``steps`` rounds of stepping each of them."""
    start = time.perf_counter()
    envs = [parallel_env(get_task(task), max_cycles=get_task(task).episode_length) for _ in range(num_envs)]
    for i, env in enumerate(envs):
        env.reset(seed=seed + i)
    build_s = time.perf_counter() - start
    actions = RandomOneHot(task, seed)
    for _ in range(warmup):
        for env in envs:
            step_raw(env, actions)
    start = time.perf_counter()
    for _ in range(steps):
        for env in envs:
            step_raw(env, actions)
    elapsed = time.perf_counter() - start
    for env in envs:
        env.close()
    return Timing(build_s, steps * num_envs / elapsed)


# ---------------------------------------------------------------------------------------- table
def guarded(measure: Callable[..., Timing], *args: Any) -> Timing:
    """Run a measurement; a failure becomes an error cell instead of ending the benchmark."""
    try:
        return measure(*args)
    except Exception as err:  # noqa: BLE001 - one broken backend must not hide the other rows
        message = f"{type(err).__name__}: {err}".splitlines()[0]
        print(f"  error: {message}", file=sys.stderr)
        return Timing(error=message)


def fmt_fps(timing: Timing) -> str:
    return f"error: {timing.error}".replace("|", "\\|") if timing.error else f"{timing.fps:,.0f}"


def fmt_ratio(timing: Timing | None, raw: Timing) -> str:
    if timing is None or timing.error or raw.error:
        return "-"
    return f"{timing.fps / raw.fps:.2f}"


def fmt_build(timing: Timing) -> str:
    return "-" if timing.error else f"{timing.build_s:.2f}"


def markdown_table(rows: Sequence[Row], compare: str) -> str:
    """The rows as a GitHub markdown table; the ``compare`` columns hold the mpe2 rows' second batching."""
    header = ["task", "backend", "num_envs", "learner-view fps", "raw-mpe2 fps", "ratio",
              f"{compare} fps", f"{compare} ratio", "build s (learner / raw)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * 6) + "|"]
    for row in rows:
        build = f"{fmt_build(row.learner)} / {fmt_build(row.raw)}"
        fps = [fmt_fps(row.learner), fmt_fps(row.raw), fmt_ratio(row.learner, row.raw)]
        old = ["-", "-"] if row.compare is None else [fmt_fps(row.compare), fmt_ratio(row.compare, row.raw)]
        cells = [row.task, row.backend, str(row.num_envs), *fps, *old, build]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def machine_line(args: argparse.Namespace) -> str:
    return (
        f"{machine_prefix(args.threads)}, mpe2 batching {args.mpe2_batching} (beside it: {args.compare_batching}), "
        f"steps {args.steps} (at most {args.max_frames} frames a cell), VMAS on {args.device}."
    )


# ----------------------------------------------------------------------------------------- main
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_task_arguments(parser, list(TASKS))
    parser.add_argument("--num-envs", nargs="+", type=int, default=[1, 16, 256])
    parser.add_argument(
        "--steps", type=int, default=500,
        help="batched steps per cell, rounded up to whole episodes (at least 2)",
    )
    parser.add_argument(
        "--max-frames", type=int, default=12_800,
        help="cap on the frames of one cell: big cells take fewer steps (never under 2 episodes)",
    )
    parser.add_argument("--warmup", type=int, default=10, help="untimed batched steps before each timed loop")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    batchings = [b for b in BATCHING if b != "none"]
    parser.add_argument("--mpe2-batching", default="vector", choices=batchings,
                        help="the mpe2 learner view's batching, the one the ratio and summary report")
    parser.add_argument("--compare-batching", default="serial", choices=[*batchings, "off"],
                        help="a second mpe2 batching timed beside it in the same run; off skips it")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", help="where the VMAS learner view steps: cpu | cuda (mpe2: cpu)")
    return parser.parse_args(argv)


def run(args: argparse.Namespace) -> list[Row]:
    """Every (task, backend, num_envs) cell; the raw mpe2 floor once per (task, num_envs)."""
    rows: list[Row] = []
    for task in args.tasks:
        steps = {n: cell_steps(task, n, args.steps, args.max_frames) for n in args.num_envs}
        raw: dict[int, Timing] = {}
        for n in args.num_envs:
            print(f"{task} raw mpe2 num_envs={n} steps={steps[n]}", file=sys.stderr)
            raw[n] = guarded(time_raw_mpe2, task, n, steps[n], args.warmup, args.seed)
        for backend in args.backends:
            for n in args.num_envs:
                print(f"{task} {backend} num_envs={n} steps={steps[n]}", file=sys.stderr)
                learner = guarded(
                    time_learner_view, task, backend, n, steps[n], args.warmup, args.seed, args.mpe2_batching,
                    args.device,
                )
                compare = None
                if backend == "mpe2" and args.compare_batching != "off":
                    print(f"{task} {backend} num_envs={n} batching={args.compare_batching}", file=sys.stderr)
                    compare = guarded(
                        time_learner_view, task, backend, n, steps[n], args.warmup, args.seed, args.compare_batching
                    )
                rows.append(Row(task, backend, n, learner, raw[n], compare))
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = run(args)
    print(markdown_table(rows, args.compare_batching))
    print()
    print(machine_line(args))
    print(summary_line(rows))


def summary_line(rows: list[Row]) -> str:
    """``summary: vmas256=F mpe2_16_ratio=R``: the learner view's frames/s on VMAS at 256
    sub-environments and its ratio to raw mpe2 at 16 (means over the tasks measured; nan if a cell
    was not asked for), for a script to read."""
    def mean(values: list[float]) -> float:
        return sum(values) / len(values) if values else math.nan

    vmas = mean([r.learner.fps for r in rows if r.backend == "vmas" and r.num_envs == 256 and not r.learner.error])
    ratio = mean([r.learner.fps / r.raw.fps for r in rows if r.backend == "mpe2" and r.num_envs == 16
                  and not r.learner.error and not r.raw.error])
    return f"summary: vmas256={vmas:.0f} mpe2_16_ratio={ratio:.2f}"


if __name__ == "__main__":
    main()

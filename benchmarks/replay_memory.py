"""Bytes per stored transition of every learner's replay, and the resident memory of a full one.

Training runs keep their replays in RAM, and on the thesis's protocol a replay holds 1M frames, so
what a frame costs decides whether a run fits a machine. For each variant of ``--variants`` this
script builds the run of ``recipes/thesis.yaml`` on ``--task`` (its networks, its pool, its replay
capacity), collects one batch, and for every learner (the policy's; the inference network's)
reports:

* **bytes/frame**: the storage's bytes per frame once allocated (every kept entry, its dtype and
  size; the replay keeps only the entries its loss reads);
* **allocated at capacity**: bytes/frame x the replay's capacity;
* **resident, filled**: the growth of the process's resident memory (``VmRSS``) while the replay
  is filled to capacity by storing the batch again and again: what the run really holds.

The embedding networks are trained for a single step: their weights do not change what a frame
costs, only their sizes do.

Example::

    python benchmarks/replay_memory.py --variants nom tom inference
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import torch
from torchrl.collectors import Collector

from vom_torchrl.config import RECIPES
from vom_torchrl.data.opponent_dataset import collect_opponent_dataset
from vom_torchrl.envs.make_env import make_env, resolve_pool
from vom_torchrl.opponent_models.store import save_opponent_model
from vom_torchrl.opponent_models.train import train_opponent_model
from vom_torchrl.opponents.reference import reference_learner, reference_name
from vom_torchrl.pipeline.config import pipeline_config
from vom_torchrl.pipeline.run import arm_config
from vom_torchrl.train.run import learner_setup
from vom_torchrl.tasks import get_task

GIB = 2**30


@dataclass(frozen=True)
class Row:
    variant: str
    learner: str
    capacity: int
    bytes_per_frame: float
    resident_gib: float


def resident_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def opponent_model(task: str, pool_name: str, backend: str, config, folder: Path) -> str:
    """A VAE of the recipe's sizes, trained one step on two episodes per member."""
    pool = resolve_pool(get_task(task), pool_name)
    learner = reference_learner(pool)

    def factory(num_envs: int, ids: list[int], env_seed: int):
        return make_env(pool.task.name, backend, num_envs, pool, seed=env_seed, opponent_id=ids)

    dataset = collect_opponent_dataset(factory, pool.task, pool.name, len(pool), 4, learner,
                                       reference_name(learner), 0.5, 0)
    model_config = replace(config, kind="vae", steps=1, log_every=1)
    model = train_opponent_model(dataset, model_config)
    return str(save_opponent_model(folder / "vae.safetensors", model, dataset, model_config))


def measure(variant: str, args: argparse.Namespace, folder: Path) -> list[Row]:
    pipeline = pipeline_config(RECIPES / "thesis.yaml", [f"task={args.task}"])
    train = replace(arm_config(pipeline, variant), task=args.task, pool=pipeline.pool_name(), progress=False)
    if train.variant in ("tom", "inference", "grover"):
        train = replace(train, opponent_model=opponent_model(args.task, train.pool, train.backend,
                                                            pipeline.opponent_model, folder))
    setup = learner_setup(train)
    collector = Collector(setup.env, setup.policy, frames_per_batch=train.frames_per_batch,
                          total_frames=train.frames_per_batch)
    batch = next(iter(collector))
    collector.shutdown()
    rows = []
    for learner in setup.learners:
        before = resident_bytes()
        learner.store(batch)
        capacity = learner.replay._storage.max_size  # frames, over every sub-environment
        while len(learner.replay) < capacity:
            learner.store(batch)
        grown = resident_bytes() - before
        per_frame = sum(t.element_size() * t[(0,) * learner.replay._storage.ndim].numel()
                        for t in learner.replay._storage._storage.values(True, True))
        rows.append(Row(variant, learner.name, capacity, float(per_frame), grown / GIB))
        learner.replay.empty()
    return rows


def markdown_table(rows: Sequence[Row]) -> str:
    lines = ["| variant | learner | capacity (frames) | bytes/frame | allocated at capacity (GiB) "
             "| resident, filled (GiB) |",
             "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r.variant} | {r.learner} | {r.capacity:,} | {r.bytes_per_frame:,.0f} | "
                     f"{r.bytes_per_frame * r.capacity / GIB:.2f} | {r.resident_gib:.2f} |")
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="speaker_listener")
    parser.add_argument("--variants", nargs="+", default=["nom", "tom", "inference"],
                        help="arms of recipes/thesis.yaml")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        rows = [row for variant in args.variants for row in measure(variant, args, Path(tmp))]
    print(markdown_table(rows))
    print()
    worst = max(rows, key=lambda r: r.bytes_per_frame * r.capacity)
    total = {v: sum(r.resident_gib for r in rows if r.variant == v) for v in args.variants}
    print(f"summary: bytes_per_frame_max={worst.bytes_per_frame:.0f} "
          f"resident_gib_max={max(total.values()):.2f} ({max(total, key=total.get)}, every replay of the run)")


if __name__ == "__main__":
    main()

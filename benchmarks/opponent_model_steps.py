"""Does the embedding network separate a pool's members better when it trains longer, or is larger?

TOM reads the VAE's embedding; where TOM stays near NOM while oracle-id stands well above it (double
speaker-listener on ``recipes/thesis_tuned.yaml``), the embedding is the first suspect. This script
takes a finished ``vom run`` folder, retrains its embedding network on the folder's own dataset with
the folder's own settings and seed (``pipeline.yaml``) except the number of steps and the
``--set`` changes (``width=200 z_dim=20``: the ``opponent_model:`` keys), and reports, at each listed
step count, the held-out IICR (eq. 5.3) and how well k-means on the held-out last-step
embeddings names the member that played (clusters matched to members by the Hungarian assignment;
chance is one over the pool's size). The folder's own model at its own step count comes first, per seed;
``--steps`` with no count reports the folder's own models only.

    python benchmarks/opponent_model_steps.py runs/thesis_tuned/double_speaker_listener \\
        --steps 2000 4000 8000 --out results/benchmarks/opponent_model_steps/DATE_TASK.md
    python benchmarks/opponent_model_steps.py runs/thesis_tuned/double_speaker_listener \\
        --steps 2000 --set width=200 --out results/benchmarks/opponent_model_steps/DATE_TASK_width.md
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import torch

from benchmark_machine import write_result
from vom_torchrl.config import load_config, load_saved_config
from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.evaluation.metrics import iicr, kmeans_clusters, true_id_accuracy
from vom_torchrl.opponent_models.store import load_opponent_model
from vom_torchrl.opponent_models.train import embed_last_step, train_opponent_model
from vom_torchrl.pipeline.config import PipelineConfig
from vom_torchrl.tasks import get_task


def separation(encoder, dataset: OpponentDataset, kind: str, seed: int) -> tuple[float, float]:
    """(held-out IICR, true-id accuracy of k-means on the held-out last-step embeddings)."""
    _, held_out = dataset.split()
    z = embed_last_step(encoder, held_out, kind)
    labels = held_out["opponent_id"][:, 0, 0]
    _, clusters = kmeans_clusters(z, z, dataset.pool_size, seed)
    return iicr(z, labels), true_id_accuracy(clusters, labels, dataset.pool_size)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a finished vom run folder with a dataset")
    parser.add_argument("--steps", type=int, nargs="*", default=[2000, 4000, 8000],
                        help="train a fresh network to each of these step counts (none: the folder's own only)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="with one model per learner seed, which (the folder's vae-sSEED), one after another")
    parser.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                        help="opponent_model keys changed for the retrained networks (e.g. width=200 z_dim=20)")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    pipeline = load_saved_config(PipelineConfig(), args.run / "pipeline.yaml")
    dataset = OpponentDataset.load(args.run / "dataset.safetensors", get_task(pipeline.task))
    per_seed = pipeline.opponent_model_per_seed
    label = f"retrained ({', '.join(args.set)})" if args.set else "retrained"
    rows = ["| network | seed | steps | held-out IICR | true-id accuracy (k-means, Hungarian) | seconds |",
            "|---|---:|---:|---:|---:|---:|"]
    for seed in args.seeds if per_seed else [pipeline.opponent_model.seed]:
        config = replace(pipeline.opponent_model, seed=seed)
        changed = load_config(config, None, args.set, run_imports=False)  # checked as a recipe's keys are
        name = f"{config.kind}-s{seed}" if per_seed else config.kind
        own, _ = load_opponent_model(args.run / "models" / f"{name}.safetensors", dataset.task, dataset.pool)
        score, accuracy = separation(own, dataset, config.kind, seed)
        rows.append(f"| the folder's models/{name} | {seed} | {config.steps} | {score:.3f} | {accuracy:.3f} | |")
        print(rows[-1], flush=True)
        for steps in args.steps:
            started = time.perf_counter()
            model = train_opponent_model(dataset, replace(changed, steps=steps, log_every=steps))
            score, accuracy = separation(model.encoder, dataset, config.kind, seed)
            seconds = time.perf_counter() - started
            rows.append(f"| {label} | {seed} | {steps} | {score:.3f} | {accuracy:.3f} | {seconds:.0f} |")
            print(rows[-1], flush=True)
    but = f" but {', '.join(args.set)}" if args.set else ""
    write_result(args.out, f"The {config.kind} network of {args.run.name} (pool {dataset.pool!r}, "
                 f"{dataset.pool_size} members, chance {1 / dataset.pool_size:.3f}), each model seed retrained on "
                 f"the folder's dataset with its settings{but} to each listed step count; measured on the "
                 f"{int(dataset.held_out.sum())} held-out episodes.", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""What ``liam``'s local encoder learns on speaker-listener against ``cyclic3``: the speaker's
identity, its goal colour, or its symbol.

The encoder reads the listener's own (o, a_{t-1}, r_{t-1}); its decoders reconstruct the speaker's
observation (the goal colour, which the listener never sees) and action (the symbol, which the
listener does see). The speaker's identity is its code, a function of (goal, symbol). This script
trains the encoder alone, on random-learner episodes, and after each block of updates probes its
last-step embedding on held-out episodes with a nearest-neighbour classifier (k = 15) for each of
the three. Chance is 1/3 for each. It runs each ``--action-weights`` setting (1: LIAM's loss; 0: the
observation decoder alone) from the same seed, one after the other, in one process.

    python benchmarks/local_encoder_probe.py --updates 750 1500 3000 \
        --out results/benchmarks/local_encoder_probe/DATE.md
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from sklearn.neighbors import KNeighborsClassifier

from benchmark_machine import write_result
from vom_torchrl.data.random_episodes import random_learner_episodes
from vom_torchrl.keys import OPPONENT_ACTION, OPPONENT_ID, OPPONENT_OBSERVATION
from vom_torchrl.modules.opponent_model import encode_episodes
from vom_torchrl.train.run import learner_setup, resolve
from vom_torchrl.training.config import TrainConfig

#: what the probe reads at each episode's last step: the member, the speaker's goal, its symbol
TARGETS = {"identity": lambda ep: ep.get(OPPONENT_ID)[:, -1].reshape(-1),
           "goal colour": lambda ep: ep.get(OPPONENT_OBSERVATION)[:, -1, 0].argmax(-1),
           "symbol": lambda ep: ep.get(OPPONENT_ACTION)[:, -1, 0].argmax(-1)}


def config(action_weight: float, width: int) -> TrainConfig:
    return TrainConfig(variant="liam", pool="cyclic3", depth=2, width=32, num_envs=50, batch_size=800,
                       replay_capacity=100_000, variant_settings={"liam": {
                           "width": width, "decoder_width": 64, "decoder_depth": 2, "lr": 3e-3, "z_dim": 8,
                           "action_weight": action_weight}})


def probe(encoder, episodes: list, length: int) -> dict[str, float]:
    """Nearest-neighbour accuracy of each target from the last-step ``z``, fitted on half the episodes."""
    z, targets = [], {name: [] for name in TARGETS}
    for chunk in episodes:
        for start in range(0, chunk.shape[1], length):
            episode = chunk[:, start:start + length]
            with torch.no_grad():
                z.append(encode_episodes(encoder, episode).get(("liam", "z"))[:, -1])
            for name, read in TARGETS.items():
                targets[name].append(read(episode))
    features = torch.cat(z).flatten(1).numpy()
    half = len(features) // 2
    accuracy = {}
    for name, values in targets.items():
        y = torch.cat(values).numpy()
        accuracy[name] = KNeighborsClassifier(15).fit(features[:half], y[:half]).score(features[half:], y[half:])
    return accuracy


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--updates", type=int, nargs="+", default=[750, 1500, 3000],
                        help="probe after these many updates (increasing)")
    parser.add_argument("--action-weights", type=float, nargs="+", default=[1.0, 0.0])
    parser.add_argument("--width", type=int, default=64, help="the encoder's width")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = ["| action_weight | updates | identity | goal colour | symbol | observation error | seconds |",
            "|---:|---:|---:|---:|---:|---:|---:|"]
    for weight in args.action_weights:
        torch.manual_seed(0)
        run_config = config(weight, args.width)
        setup = learner_setup(run_config)
        policy, encoder_learner = setup.learners
        pool = resolve(run_config).pool
        for chunk in random_learner_episodes(pool.task, "vmas", pool, 2000, 50, setup.env_transforms, seed=1):
            policy.store(chunk)
        held_out = list(random_learner_episodes(pool.task, "vmas", pool, 1000, 50, setup.env_transforms, seed=7))
        done, started = 0, time.perf_counter()
        for target in args.updates:
            for i in range(done, target):
                out = encoder_learner.update(i)
            done = target
            accuracy = probe(encoder_learner.loss.encoder, held_out, setup.episode_length)
            rows.append(f"| {weight:g} | {target} | {accuracy['identity']:.3f} | {accuracy['goal colour']:.3f} | "
                        f"{accuracy['symbol']:.3f} | {float(out['observation_error']):.4f} | "
                        f"{time.perf_counter() - started:.0f} |")
            print(rows[-1], flush=True)
    write_result(args.out, "Nearest-neighbour accuracy (k = 15) of the last-step embedding on 1,000 held-out "
                 "random-learner episodes against cyclic3 (chance 0.333 each); the observation error of the last "
                 "update (0.0556 is the error of predicting the goal colour's mean, no information).", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

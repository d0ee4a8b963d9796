"""The hand-written reference learner's return on a results folder's own evaluation episodes.

Issue 31's bar for a protocol that "learns" is that NOM and oracle-id reach the mean return of the
task's hand-written reference learner with the same pool. docs/pools.md gives the *opponents'* team
return against that learner, which is the learner's own return only on the cooperative tasks; on
predator-prey the learner is the prey, whose reward is not the predators'. This script plays the
reference learner (the fleeing prey, the uncovered-landmark agent, the decoding listener, the code
partner: ``opponents/reference.py``) greedily on each seed's evaluation env of one arm in a
committed results folder (its ``config.yaml``: pool, episodes and seed), so its return is read on
the very episodes the arm's final greedy return was.

    python benchmarks/reference_learner_return.py results/thesis_tuned/predator_prey \\
        --out results/benchmarks/reference_learner_return/DATE_predator_prey_thesis_tuned.md
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from benchmark_machine import script_exit, write_result
from vom_torchrl.config import load_saved_config
from vom_torchrl.envs.make_env import resolve_pool
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.opponents.reference import reference_learner, reference_name
from vom_torchrl.pretraining.references import evaluation_returns
from vom_torchrl.tasks import get_task
from vom_torchrl.training.config import TrainConfig


def reference_return(config: TrainConfig) -> tuple[str, float]:
    """(the reference learner's name, its mean greedy return on ``config``'s evaluation episodes)."""
    pool = resolve_pool(get_task(config.task), config.pool)
    learner = reference_learner(pool)
    name = reference_name(learner)
    return name, evaluation_returns(config, pool, {name: learner})[name]


def arm_folders(results: Path, arm: str) -> list[Path]:
    """``results/arms/ARM-sS`` for every seed, in seed order."""
    folders = sorted((results / "arms").glob(f"{arm}-s*"), key=lambda p: int(p.name.rsplit("-s", 1)[1]))
    if not folders:
        raise VomError(f"no arm {arm!r} in {results / 'arms'}")
    return folders


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="a committed results folder (vom results collect)")
    parser.add_argument("--arms", nargs="+", default=["nom", "oracle_id"],
                        help="the arms beside it; the first one's evaluation episodes, per seed, are played")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = ["| seed | reference learner | its return | " + " | ".join(args.arms) + " |",
            "|---:|---|---:|" + "---:|" * len(args.arms)]
    table = []  # per seed: the reference's return, then each arm's
    for folders in zip(*(arm_folders(args.results, arm) for arm in args.arms), strict=True):
        config = load_saved_config(TrainConfig(), folders[0] / "config.yaml")
        name, value = reference_return(config)
        table.append([value, *(json.loads((f / "result.json").read_text())["final_eval"]["eval/return_mean"]
                               for f in folders)])
        rows.append(f"| {config.seed} | {name} | " + " | ".join(f"{v:.2f}" for v in table[-1]) + " |")
    means = [mean_and_2se(list(column)) for column in zip(*table)]
    rows.append(f"| mean ± 2 s.e. | {name} | " + " | ".join(f"{m:.2f} ± {e:.2f}" for m, e in means) + " |")
    write_result(args.out, f"The reference learner of {args.results} (task {config.task}, pool {config.pool!r}), "
                 f"played greedily on the evaluation episodes of arm {args.arms[0]} ({config.eval_episodes} per "
                 "seed, the arm's own seeds, which every arm of the folder shares), beside each arm's final greedy "
                 "return.", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(script_exit(main))

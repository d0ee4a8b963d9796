"""What a trained spread learner does, beside the hand-written agents: does it go to a landmark?

On spread every learner so far ends between -31 and -34, below the uncovered-landmark agent
(docs/replication.md). This script plays, greedily and on the same episodes against the pool
(members spread evenly), the uncovered-landmark agent, a learner that never moves (always the
no-op), a uniformly random learner and each given trained run (``vom run`` arm folders), and
prints per policy: the return, the learner's distance at the last step to its nearest landmark
and to the landmark its teammates cover least, and how often it picks each action (no-op, -x,
+x, -y, +y).

    python benchmarks/spread_behaviour.py RUN/arms/nom-s0 ... --out results/benchmarks/spread_behaviour/DATE.md
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from benchmark_machine import write_result
from vom_torchrl.envs import make_env
from vom_torchrl.keys import ACTION, OBSERVATION, REWARD
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.reference import uncovered_landmark_agent
from vom_torchrl.tasks import MOVE_ACTIONS, get_task
from vom_torchrl.train.run import restore


class _Action(nn.Module):
    """Always the same one-hot move (the no-op), or a uniformly random one."""

    def __init__(self, random: bool) -> None:
        super().__init__()
        self.random = random

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        index = (torch.randint(MOVE_ACTIONS, obs.shape[:-1]) if self.random
                 else torch.zeros(obs.shape[:-1], dtype=torch.long))
        return nn.functional.one_hot(index, MOVE_ACTIONS).to(torch.float32)


def behaviour(policy: TensorDictModuleBase, pool: OpponentPool, episodes: int, seed: int,
              transforms: list | None = None) -> dict[str, float | list[int]]:
    """Greedy episodes against ``pool``, members spread evenly: return and where the learner ends."""
    env = make_env("spread", "vmas", episodes, pool, seed=seed, opponent_id=[i % len(pool) for i in range(episodes)])
    for transform in transforms or []:
        env.append_transform(transform)
    torch.manual_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(25, policy, break_when_any_done=False)
    obs = td.get(OBSERVATION)[:, -1, 0]  # the last step: vel 0:2, pos 2:4, landmarks 4:10, teammates 10:14
    landmarks, mates = obs[..., 4:10].unflatten(-1, (3, 2)), obs[..., 10:14].unflatten(-1, (2, 2))
    covered = (landmarks[:, None] - mates[:, :, None]).norm(dim=-1).min(1).values  # each landmark's nearest mate
    least = covered.argmax(-1, keepdim=True)
    mine = landmarks.norm(dim=-1)
    actions = td.get(ACTION)[:, :, 0].argmax(-1).flatten()
    return {"return": td.get(("next", *REWARD)).sum(1).mean().item(),
            "nearest": mine.min(-1).values.mean().item(),
            "least covered": mine.gather(-1, least).mean().item(),
            "actions": torch.bincount(actions, minlength=MOVE_ACTIONS).tolist()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="*", type=Path, help="trained spread runs (vom run arm folders)")
    parser.add_argument("--pool", default="maddpg")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    pool = OpponentPool.shipped(get_task("spread"), args.pool)
    keys = {"in_keys": [OBSERVATION], "out_keys": [ACTION]}
    policies: dict[str, tuple[TensorDictModuleBase, list]] = {
        "uncovered-landmark agent": (uncovered_landmark_agent(), []),
        "never moves (no-op)": (TensorDictModule(_Action(random=False), **keys), []),
        "uniformly random": (TensorDictModule(_Action(random=True), **keys), []),
    }
    for run in args.runs:
        _, setup = restore(run)
        policies["/".join(run.parts[-3:])] = (setup.policy, setup.env_transforms())  # OUT/arms/ARM-sS
    rows = ["| learner | return | last-step distance to its nearest landmark | to the least-covered landmark | "
            "actions: no-op / -x / +x / -y / +y |", "|---|---:|---:|---:|---|"]
    for name, (policy, transforms) in policies.items():
        found = behaviour(policy, pool, args.episodes, args.seed, transforms)
        counts = found["actions"]
        assert isinstance(counts, list)
        shares = " / ".join(f"{100 * c / sum(counts):.0f}%" for c in counts)
        rows.append(f"| {name} | {found['return']:.2f} | {found['nearest']:.3f} | {found['least covered']:.3f} | "
                    f"{shares} |")
        print(rows[-1], flush=True)
    write_result(args.out, f"{args.episodes} greedy episodes against spread's `{args.pool}` pool (members spread "
                 f"evenly), seed {args.seed}; the distances are the learner's at the last of 25 steps.", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where an inference agent loses to TOM: its inference network, or the policy trained beside it.

An inference agent is two networks: the inference network, which infers the opponent's embedding
from the agent's own (o, a, r), and the actor that reads it. This script plays a trained inference
run (``--inference``) twice on the same greedy episodes, opponents spread evenly:

* with its own actor;
* with the actor of another run (``--actor``, say the TOM run of the same seed and embedding
  network), reading the inference network's embedding exactly where TOM's actor read the VAE's.

``--baselines`` (say NOM's and TOM's runs) are played as they are on the same episodes, for
the scale. If the swapped actor does much better, the inference network carries the opponent's identity and
the inference arm's *policy training* is what falls short. It also prints, step by step, how often
the inference mean lies nearest the true opponent's centre of last-step VAE embeddings, and the
mean reward at a few steps.

Example (a ``vom run`` folder with a ``tom`` and an ``inference`` arm of seed 0), from the folder
``vom run`` ran in, since a run's config names its opponent model relative to it::

    python benchmarks/inference_actor_swap.py --inference runs/speaker_listener/arms/inference-s0 \\
        --actor runs/speaker_listener/arms/tom-s0 \\
        --baselines runs/speaker_listener/arms/nom-s0 runs/speaker_listener/arms/tom-s0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from tensordict import TensorDictBase

from vom_torchrl.keys import REWARD
from vom_torchrl.tasks import get_task
from vom_torchrl.train.run import restore, trained_state
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.evaluate import play_greedy
from vom_torchrl.training.loop import EVAL_SEED_OFFSET, Setup
from vom_torchrl.training.policy_learners import POLICY

#: the actor's entries in the policy loss's state dict
ACTOR_PREFIX = "actor_network_params."
#: these episodes are apart from the evaluation curve's and the identification's
SEED_OFFSET = 3


def actor_state(run_dir: Path, setup: Setup) -> dict[str, torch.Tensor]:
    """The actor's weights of a run's last checkpoint, checked against ``setup``'s pool (a swap needs one pool)."""
    policy = trained_state(run_dir, setup.pool)["learners"][POLICY]["loss"]
    return {k: v for k, v in policy.items() if k.startswith(ACTOR_PREFIX)}


def episodes(config: TrainConfig, setup: Setup) -> TensorDictBase:
    """The same greedy episodes for every row: the run's evaluation env, seeded apart."""
    return play_greedy(setup.eval_env, setup.policy, get_task(config.task).episode_length,
                       config.seed + EVAL_SEED_OFFSET + SEED_OFFSET)


def per_step_reward(rollout: TensorDictBase) -> torch.Tensor:
    """``[episodes, T]``: the learner's reward, averaged over its agent dimension."""
    reward = rollout["next", REWARD].float()
    return reward.reshape(*reward.shape[:2], -1).mean(-1)


def identified_per_step(rollout: TensorDictBase) -> torch.Tensor:
    """``[T]``: the share of episodes whose inference mean lies nearest the true opponent's centre
    of last-step VAE means."""
    ids = rollout[:, 0]["opponent_id"].flatten().long()
    embedding = rollout["next", "embedding", "loc"].flatten(2)
    inferred = rollout["next", "inference", "loc"].flatten(2)
    centres = torch.stack([embedding[ids == k, -1].mean(0) for k in range(int(ids.max()) + 1)])
    nearest = torch.cdist(inferred.flatten(0, 1), centres).argmin(-1).view(inferred.shape[:2])
    return (nearest == ids[:, None]).float().mean(0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inference", type=Path, required=True, help="a trained inference run folder")
    parser.add_argument("--actor", type=Path, required=True, help="the run whose actor is swapped in")
    parser.add_argument("--baselines", type=Path, nargs="*", default=[], help="runs played as they are")
    parser.add_argument("--episodes", type=int, default=600)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    config, setup = restore(args.inference, eval_episodes=args.episodes)
    setup.env.close(raise_if_closed=False)
    steps = [0, 2, 5, 10, get_task(config.task).episode_length - 1]
    print(f"{args.episodes} greedy episodes, opponents spread evenly, the same for every row")
    print("| agent | return | " + " | ".join(f"reward at t={t}" for t in steps) + " |")
    print("|---|---:|" + "---:|" * len(steps))

    def row(label: str, rollout: TensorDictBase) -> None:
        reward = per_step_reward(rollout)
        print(f"| {label} | {reward.sum(1).mean():.2f} | "
              + " | ".join(f"{reward[:, t].mean():.3f}" for t in steps) + " |")

    for run_dir in args.baselines:
        baseline_config, baseline = restore(run_dir, eval_episodes=args.episodes)
        baseline.env.close(raise_if_closed=False)
        row(f"{run_dir}, as trained", episodes(baseline_config, baseline))
    own = episodes(config, setup)
    row(f"{args.inference}, its own actor", own)
    shares = identified_per_step(own)
    setup.learner.loss.load_state_dict(actor_state(args.actor, setup), strict=False)
    row(f"{args.inference}, the actor of {args.actor}", episodes(config, setup))
    print("inference mean nearest the true opponent's centre, by step: "
          + " ".join(f"{s:.2f}" for s in shares.tolist()))


if __name__ == "__main__":
    main()

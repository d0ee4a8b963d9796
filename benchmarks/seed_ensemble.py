"""Seeds as one batch: what a TD3 update costs per seed when K seeds train as one stacked ensemble.

The speed issue's part 4 asks whether training an arm's seeds in one process, with their
parameters stacked, beats training them one by one. This probe answers the upper-bound question
in bare PyTorch, before any library code is written for it:

* **one by one**: ``K`` independent :class:`BareTD3` updates (the benchmark's bare update in
  ``train_throughput.py``, the fastest single-seed update we have), one after another;
* **stacked**: :class:`StackedTD3`, the same maths for ``K`` members at once. Every layer is a
  ``[K, in, out]`` weight applied with ``torch.baddbmm``; the two critics are stacked as ``2K``
  members; Adam (fused) steps the stacked tensors, which is ``K`` independent Adams because Adam
  is elementwise; gradient-norm clipping is per member; Polyak averaging is one ``_foreach_lerp_``.

Both run at one thread on the same batches, taking turns, so other load slows both alike. The
line it prints per size is the seed-update rate of each and their ratio; the speed issue ships
the ensemble only if the end-to-end gain reaches 1.3x, and the update is the upper bound of that
gain wherever the update is most of the wall clock (about nine tenths on the quick default).

Example::

    python benchmarks/seed_ensemble.py --members 1 3 6
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
from train_throughput import SIZES, BareTD3, Batch  # noqa: E402  (a sibling benchmark script)

from vom_torchrl.objectives.td3_gumbel import REWARD_NORM_EPS  # noqa: E402
from vom_torchrl.tasks import get_task  # noqa: E402
from vom_torchrl.training.config import TrainConfig  # noqa: E402


class StackedMLP(nn.Module):
    """``members`` MLPs of ``depth`` linear layers as stacked ``[members, in, out]`` weights."""

    def __init__(self, members: int, in_features: int, out_features: int, depth: int, width: int) -> None:
        super().__init__()
        sizes = [in_features] + [width] * (depth - 1) + [out_features]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:]):
            layer = [nn.Linear(a, b) for _ in range(members)]  # nn.Linear's own initialisation
            self.weights.append(nn.Parameter(torch.stack([m.weight.detach().T for m in layer])))
            self.biases.append(nn.Parameter(torch.stack([m.bias.detach() for m in layer]).unsqueeze(1)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``[members, batch, in]``."""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = x.relu()
        return x


def stacked_gumbel_one_hot(logits: torch.Tensor, heads: Sequence[int]) -> torch.Tensor:
    return torch.cat([F.gumbel_softmax(h, hard=True) for h in logits.split(list(heads), dim=-1)], dim=-1)


class StackedTD3:
    """:class:`BareTD3`'s update for ``members`` seeds at once; each member its own weights,
    optimiser state, gradient clipping and batch."""

    def __init__(self, members: int, obs_dim: int, heads: Sequence[int], config: TrainConfig) -> None:
        self.k, self.heads, self.config = members, list(heads), config
        act = sum(heads)
        self.actor = StackedMLP(members, obs_dim, act, config.depth, config.width)
        self.critics = StackedMLP(2 * members, obs_dim + act, 1, config.depth, config.width)
        self.target_actor = StackedMLP(members, obs_dim, act, config.depth, config.width).requires_grad_(False)
        self.target_critics = StackedMLP(2 * members, obs_dim + act, 1, config.depth,
                                         config.width).requires_grad_(False)
        self.target_actor.load_state_dict(self.actor.state_dict())
        self.target_critics.load_state_dict(self.critics.state_dict())
        BareTD3.optimise(self, config)

    def _twin(self, net: StackedMLP, x: torch.Tensor) -> torch.Tensor:
        """Both critics of every member: ``[2, K, batch, 1]`` for ``x`` of ``[K, batch, in]``."""
        return net(x.repeat(2, 1, 1)).view(2, self.k, x.shape[1], 1)

    def update(self, batch: Batch) -> None:
        """``batch``: each field ``[K, batch, features]``, one slice per member."""
        config = self.config
        logits = self.actor(batch.obs)
        action = stacked_gumbel_one_hot(logits, self.heads)
        # the actor's term reads critic 1 of each member; its gradient goes to the actor only
        q_actor = self.critics(torch.cat([batch.obs, action], -1).repeat(2, 1, 1))[: self.k]
        loss_actor = (-q_actor.mean((1, 2)) + config.logit_regularization * logits.pow(2).mean((1, 2))).sum()
        reward = ((batch.reward - batch.reward.mean(1, keepdim=True))
                  / (batch.reward.std(1, keepdim=True) + REWARD_NORM_EPS))
        with torch.no_grad():
            next_action = stacked_gumbel_one_hot(self.target_actor(batch.next_obs), self.heads)
            next_value = self._twin(self.target_critics, torch.cat([batch.next_obs, next_action], -1)).min(0).values
            target = reward + config.gamma * (1 - batch.terminated) * next_value
        q = self._twin(self.critics, torch.cat([batch.obs, batch.action], -1))
        loss_qvalue = (q - target).pow(2).mean((2, 3)).sum()  # per member and critic, summed
        actor_grads = torch.autograd.grad(loss_actor, self.actor_params)
        self.opt_critic.zero_grad()
        loss_qvalue.backward()
        for p, grad in zip(self.actor_params, actor_grads):
            p.grad = grad
        clip_per_member(self.critic_params, config.grad_clip, self.k, pairs=2)
        self.opt_critic.step()
        clip_per_member(self.actor_params, config.grad_clip, self.k, pairs=1)
        self.opt_actor.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.targets, self.sources, config.tau)


def clip_per_member(params: list[nn.Parameter], max_norm: float, members: int, pairs: int) -> None:
    """``clip_grad_norm_`` for each member separately; a member's critics are rows ``m`` and
    ``members + m`` of the stacked ``2K`` critics (``pairs=2``), clipped together as one group."""
    squares = torch.stack([p.grad.pow(2).flatten(1).sum(1) for p in params]).sum(0)  # [pairs * K]
    norms = squares.view(pairs, members).sum(0).sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0).repeat(pairs)
    for p in params:
        p.grad.mul_(scale.view(-1, *([1] * (p.grad.ndim - 1))))


def random_batches(n: int, k: int, batch: int, obs_dim: int, heads: Sequence[int]) -> list[Batch]:
    """``n`` batches of ``[k, batch, ...]`` with one-hot actions and a few terminations."""
    out = []
    for _ in range(n):
        action = torch.cat([F.one_hot(torch.randint(h, (k, batch)), h).float() for h in heads], -1)
        out.append(Batch(torch.randn(k, batch, obs_dim), action, torch.randn(k, batch, 1),
                         torch.randn(k, batch, obs_dim), (torch.rand(k, batch, 1) < 0.04).float()))
    return out


def seed_updates_per_second(members: int, size: str, args: argparse.Namespace) -> tuple[float, float]:
    """(one by one, stacked) seed-updates per second for ``members`` seeds, taking turns."""
    depth, width, batch = SIZES[size]
    spec = get_task(args.task)
    config = TrainConfig(depth=depth, width=width, batch_size=batch)
    obs_dim, heads = spec.learner_obs_dim, spec.learner_action_heads
    singles = [BareTD3(obs_dim, heads, config) for _ in range(members)]
    stacked = StackedTD3(members, obs_dim, heads, config)
    batches = random_batches(args.warmup + args.updates, members, batch, obs_dim, heads)

    def one_by_one(b: Batch) -> None:
        for m, single in enumerate(singles):
            single.update(Batch(*(t[m] for t in b)))

    spent = [0.0, 0.0]
    for i, b in enumerate(batches):
        for j, step in enumerate((one_by_one, stacked.update)):
            start = time.perf_counter()
            step(b)
            if i >= args.warmup:
                spent[j] += time.perf_counter() - start
    return tuple(members * args.updates / s for s in spent)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, nargs="+", default=[1, 3, 6])
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    parser.add_argument("--task", default="speaker_listener")
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=30)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {args.threads} thread(s), task {args.task}, {args.updates} timed updates")
    print("| size | seeds | one by one (seed-updates/s) | stacked (seed-updates/s) | stacked / one by one |")
    print("|---|---:|---:|---:|---:|")
    best = {}
    for size in args.sizes:
        for k in args.members:
            single, stacked = seed_updates_per_second(k, size, args)
            best[size] = max(best.get(size, 0.0), stacked / single)
            print(f"| {size} | {k} | {single:.0f} | {stacked:.0f} | {stacked / single:.2f} |", flush=True)
    print("summary: " + " ".join(f"{size}_best_ratio={r:.2f}" for size, r in best.items()
                                 if math.isfinite(r)))


if __name__ == "__main__":
    main()

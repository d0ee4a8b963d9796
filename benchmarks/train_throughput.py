"""Gradient updates per second of the training loop, set beside a bare-PyTorch TD3 update.

Training at one update per frame is bound by the update, not the simulator, so this script
measures what one ``GumbelTD3Loss`` update costs and how much of it is TensorDict/TorchRL
machinery. For each task and backend it runs, in one process:

* **loop**: :func:`vom_torchrl.train.run.train` at each of ``--sizes`` (``thesis``: 4 linear
  layers of 200 units, batch 100; ``quick``: the quick default's 3 x 128, batch 256) for a short run in a temporary
  directory. Its ``metrics.csv`` gives the
  frames/s of the whole loop (the greedy evaluation at frame 0 included; the one checkpoint,
  written after the last batch, not) and the updates/s of the update phases (replay sampling
  included). Frames/s without the update phases is the collection side: env, policy, replay
  writes, logging and that first evaluation.
* **update-only**: the loop's own ``Learner.update`` (loss, one backward, clipping, two Adam steps, the
  soft target update) timed on batches sampled beforehand from the run's replay, restored with
  its models from the run's checkpoint; no sampling, collection or logging is timed.
* **bare PyTorch**: the same TD3 update written with plain ``torch.nn``: twin critic MLPs and an
  actor MLP with target copies, straight-through Gumbel-softmax actions, the reward
  normalisation of eq. 5.1, the min of the twin targets, ``gamma * (1 - terminated)``, the actor
  loss ``-Q1 + 1e-3 * mean(logits ** 2)``, fused Adam (as the library's), gradient-norm clipping
  and Polyak averaging. It starts from the library's weights and runs as many updates on the same batches, converted to
  plain tensors beforehand. Before timing, both losses are computed on the first batch from the
  same seed and must agree, which checks that the two updates do the same maths.
* **compiled**: update-only again, for a second learner restored from the same checkpoint with
  ``compile: true`` (its loss's forward through ``torch.compile``), on its own copies of the same
  batches. Its first update runs eagerly and its second compiles, both inside the untimed warm-up.

The three take turns, update by update, so that other load on the machine slows them alike. The
ratios (library / bare) say what fraction of the bare update rate the library keeps, eager and
compiled.

Threads: everything is meant to run at ``--threads``, but TorchRL's ``SerialEnv.close`` (the
mpe2 backend) sets torch's thread count back up to the pool size, and the Collector closes its
env after its last batch, so the loop's last batch of updates may run at more threads. The
table shows the count ``train()`` left behind; the isolated timings reset it to ``--threads``.

Example::

    python benchmarks/train_throughput.py --tasks speaker_listener spread --backends mpe2 vmas
"""

from __future__ import annotations

import argparse
import copy
import logging
import math
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import nn
from torch.nn.utils import clip_grad_norm_

from benchmark_machine import add_task_arguments, machine_prefix

from vom_torchrl.data.replay import TransitionReplay
from vom_torchrl.modules.actor import ACTION, OBSERVATION
from vom_torchrl.objectives.td3_gumbel import REWARD_NORM_EPS
from vom_torchrl.tasks import get_task
from vom_torchrl.train.run import learner_setup, resolve, train
from vom_torchrl.training.checkpoint import load_checkpoint, run_identity
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.learner import Learner
from vom_torchrl.training.logger import metric_series
from vom_torchrl.training.loop import CHECKPOINT, load_learned

#: first-batch losses of the library and the bare update must agree to this relative tolerance
AGREEMENT_RTOL = 1e-4


@dataclass(frozen=True)
class LoopRates:
    """What the real loop's ``metrics.csv`` says: frames/s overall and without updates, updates/s."""

    fps: float
    collect_fps: float
    ups: float
    threads_after: int  # torch.get_num_threads() once train() returned


@dataclass(frozen=True)
class Row:
    """One line of the table (``error`` set when the cell could not be measured)."""

    task: str
    backend: str
    size: str
    loop: LoopRates | None = None
    update_only_ups: float = math.nan
    bare_ups: float = math.nan
    compiled_ups: float = math.nan
    error: str | None = None


class Batch(NamedTuple):
    """One replay batch as plain ``[batch, features]`` tensors (the learner group has one agent)."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor  # float, 1.0 where the episode ended by termination


# ----------------------------------------------------------------------------------------- loop
#: network sizes measured: (depth, width, batch); the thesis's (table 5.2) and the quick default's
SIZES = {"thesis": (4, 200, 100), "quick": (3, 128, 256)}


def loop_config(task: str, backend: str, size: str, args: argparse.Namespace, run_dir: Path) -> TrainConfig:
    """A short run at one of :data:`SIZES`; one segment, so one checkpoint at its end."""
    depth, width, batch = SIZES[size]
    return TrainConfig(
        task=task, backend=backend, seed=args.seed, num_envs=args.num_envs,
        total_frames=args.total_frames, frames_per_batch=args.frames_per_batch,
        warmup_frames=args.warmup_frames, updates_per_batch=args.updates_per_batch,
        batch_size=batch, depth=depth, width=width, replay_capacity=args.total_frames,
        eval_every=args.total_frames, eval_episodes=args.eval_episodes,
        checkpoint_every=args.total_frames, run_dir=str(run_dir), threads=args.threads, progress=False,
        device=args.device if backend == "vmas" else "cpu",
    )


def loop_rates(metrics: Path, config: TrainConfig, threads_after: int) -> LoopRates:
    """Rates of the whole run from its metrics; updates/s is total updates over total update time."""
    _, cumulative_fps = metric_series(metrics, "timers/frames_per_second")
    _, update_rates = metric_series(metrics, "timers/updates_per_second")
    elapsed = config.total_frames / cumulative_fps[-1]
    update_s = sum(config.updates_per_batch / rate for rate in update_rates)
    return LoopRates(
        fps=cumulative_fps[-1],
        collect_fps=config.total_frames / (elapsed - update_s),
        ups=len(update_rates) * config.updates_per_batch / update_s,
        threads_after=threads_after,
    )


def restore(config: TrainConfig) -> tuple[Learner, TransitionReplay]:
    """The run's policy learner (loss, optimisers, replay), as its checkpoint left it."""
    path = Path(config.run_dir) / CHECKPOINT
    state = load_checkpoint(path, run_identity(config, resolve(config).pool))
    setup = learner_setup(config)
    setup.env.close()
    setup.eval_env.close()
    load_learned(setup, state, path)
    learner = setup.learner
    learner.load_state_dict(state["learners"][learner.name])
    return learner, learner.replay


def plain(batch: TensorDictBase) -> Batch:
    """The entries the TD3 update reads, as contiguous ``[batch, features]`` tensors."""
    n = batch.shape[0]
    return Batch(
        obs=batch[OBSERVATION].reshape(n, -1).clone(),
        action=batch[ACTION].reshape(n, -1).clone(),
        reward=batch["next", "agent", "reward"].reshape(n, -1).clone(),
        next_obs=batch[("next", *OBSERVATION)].reshape(n, -1).clone(),
        terminated=batch["next", "terminated"].reshape(n, -1).float(),
    )


# ---------------------------------------------------------------------------------- bare torch
def mlp(in_features: int, out_features: int, depth: int, width: int) -> nn.Sequential:
    """``depth`` linear layers with ReLU between them, the thesis's way of counting."""
    sizes = [in_features] + [width] * (depth - 1)
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(sizes[-1], out_features))
    return nn.Sequential(*layers)


def gumbel_one_hot(logits: torch.Tensor, heads: Sequence[int]) -> torch.Tensor:
    """A straight-through hard Gumbel-softmax sample per action head."""
    return torch.cat([F.gumbel_softmax(head, hard=True) for head in logits.split(list(heads), dim=-1)], dim=-1)


class BareTD3:
    """TD3 with Gumbel-softmax actions in plain PyTorch: no TensorDict, no vmap, no TorchRL."""

    def __init__(self, obs_dim: int, heads: Sequence[int], config: TrainConfig) -> None:
        self.heads = list(heads)
        self.config = config
        self.actor = mlp(obs_dim, sum(heads), config.depth, config.width)
        self.critics = nn.ModuleList(mlp(obs_dim + sum(heads), 1, config.depth, config.width) for _ in range(2))
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critics = copy.deepcopy(self.critics).requires_grad_(False)
        self.optimise(config)

    def optimise(self, config: TrainConfig) -> None:
        """The parameter lists, the (target, source) pairs and the two fused Adams, from ``actor``,
        ``critics`` and their targets (shared with the stacked update of ``seed_ensemble.py``)."""
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critics.parameters())
        self.sources = self.actor_params + self.critic_params
        self.targets = list(self.target_actor.parameters()) + list(self.target_critics.parameters())
        self.opt_actor = torch.optim.Adam(self.actor_params, lr=config.lr_actor, fused=True)
        self.opt_critic = torch.optim.Adam(self.critic_params, lr=config.lr_critic, fused=True)

    def load_library_weights(self, learner: Learner) -> None:
        """Copy the weights (and target weights) of a ``GumbelTD3Loss``; leaves share layer order."""
        loss = learner.loss
        pairs = [
            (self.actor_params, [loss.actor_network_params]),
            (self.critic_params, [loss.qvalue_network_params[i] for i in range(2)]),
            (list(self.target_actor.parameters()), [loss.target_actor_network_params]),
            (list(self.target_critics.parameters()), [loss.target_qvalue_network_params[i] for i in range(2)]),
        ]
        with torch.no_grad():
            for mine, theirs in pairs:
                leaves = [leaf for params in theirs for leaf in params.values(True, True)]
                if [p.shape for p in mine] != [leaf.shape for leaf in leaves]:
                    raise RuntimeError("library and bare networks have different layers")
                for p, leaf in zip(mine, leaves):
                    p.copy_(leaf)

    def losses(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loss_actor, loss_qvalue)``, drawing Gumbel noise in the library's order (actor first)."""
        logits = self.actor(batch.obs)
        q_actor = self.critics[0](torch.cat([batch.obs, gumbel_one_hot(logits, self.heads)], dim=-1))
        loss_actor = -q_actor.mean() + self.config.logit_regularization * logits.pow(2).mean()
        reward = (batch.reward - batch.reward.mean()) / (batch.reward.std() + REWARD_NORM_EPS)
        with torch.no_grad():
            next_action = gumbel_one_hot(self.target_actor(batch.next_obs), self.heads)
            next_input = torch.cat([batch.next_obs, next_action], dim=-1)
            next_value = torch.min(*(critic(next_input) for critic in self.target_critics))
            target = reward + self.config.gamma * (1 - batch.terminated) * next_value
        current_input = torch.cat([batch.obs, batch.action], dim=-1)
        loss_qvalue = sum((critic(current_input) - target).pow(2).mean() for critic in self.critics)
        return loss_actor, loss_qvalue

    def update(self, batch: Batch) -> None:
        """One update: the actor's gradient reaches the actor only, the critics' the critics only."""
        loss_actor, loss_qvalue = self.losses(batch)
        actor_grads = torch.autograd.grad(loss_actor, self.actor_params)
        self.opt_critic.zero_grad()
        loss_qvalue.backward()
        for p, grad in zip(self.actor_params, actor_grads):
            p.grad = grad
        clip_grad_norm_(self.critic_params, self.config.grad_clip, foreach=True)
        self.opt_critic.step()
        clip_grad_norm_(self.actor_params, self.config.grad_clip, foreach=True)
        self.opt_actor.step()
        with torch.no_grad():
            for target, source in zip(self.targets, self.sources):
                target.lerp_(source, self.config.tau)


# ------------------------------------------------------------------------------------- timing
def check_agreement(learner: Learner, bare: BareTD3, batch: TensorDictBase, seed: int) -> None:
    """Both losses on one batch from the same seed: finite and equal, or the comparison is void."""
    torch.manual_seed(seed)
    out = learner.loss(batch)
    library = (out["loss_actor"].item(), out["loss_qvalue"].item())
    torch.manual_seed(seed)
    mine = tuple(loss.item() for loss in bare.losses(plain(batch)))
    print(f"  first-batch losses (actor, critic): library {library}, bare {mine}", file=sys.stderr)
    ok = all(math.isfinite(b) and math.isclose(a, b, rel_tol=AGREEMENT_RTOL) for a, b in zip(library, mine))
    if not ok:
        raise RuntimeError(f"bare losses {mine} disagree with the library's {library}")


def interleaved_updates_per_second(steps: Sequence[Callable[[Any, int], object]], batches: Sequence[Sequence[Any]],
                                   warmup: int, sync: Callable[[], None] = lambda: None) -> list[float]:
    """Each ``steps[k]`` over ``batches[k]``, taking turns update by update (so that other load on
    the machine slows every contender alike): ``warmup`` rounds untimed, then every batch timed.
    ``sync`` waits for queued work (a GPU's) before the clock is read."""
    for i in range(warmup):
        for step, own in zip(steps, batches):
            step(own[i], i)
    spent = [0.0] * len(steps)
    for i in range(len(batches[0])):
        for k, (step, own) in enumerate(zip(steps, batches)):
            sync()
            start = time.perf_counter()
            step(own[i], warmup + i)
            sync()
            spent[k] += time.perf_counter() - start
    return [len(batches[0]) / t for t in spent]


def measure(task: str, backend: str, size: str, args: argparse.Namespace) -> Row:
    """The loop, then the loop's update alone, the bare update and the compiled update, taking turns."""
    with tempfile.TemporaryDirectory() as tmp:
        config = loop_config(task, backend, size, args, Path(tmp) / "run")
        print(f"{task} {backend} {size}: loop, {config.total_frames} frames", file=sys.stderr)
        train(config)
        loop = loop_rates(Path(config.run_dir) / "metrics.csv", config, torch.get_num_threads())
        learner, replay = restore(config)
        compiled, _ = restore(replace(config, compile=True))  # the same weights, optimisers and replay
    # Closing a SerialEnv (mpe2) sets torch's threads back towards the pool size; the Collector
    # closes its env after its last batch, train() and restore() close theirs. Undo that here.
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    batches = [replay.sample() for _ in range(args.updates)]
    spec = get_task(task)
    with torch.device(config.device):  # beside the library's networks, on its device
        bare = BareTD3(spec.learner_obs_dim, spec.learner_action_heads, config)
    bare.load_library_weights(learner)
    check_agreement(learner, bare, batches[0].clone(), args.seed)  # a copy: the loss writes its td_error in
    print(f"{task} {backend} {size}: {args.updates} updates, library, bare and compiled taking turns "
          f"(the compilation in the {args.warmup_updates} untimed)", file=sys.stderr)
    # The warm-up reuses the timed batches, and a batch the loss has written its td_error in has one
    # key more, which the compiled loss's guards would recompile for inside the timed updates: it
    # gets a shallow copy of each (tens of microseconds, against an update's tens of milliseconds).
    update_only, bare_ups, compiled_ups = interleaved_updates_per_second(
        [lambda b, i: learner.update(i, b), lambda b, i: bare.update(b),
         lambda b, i: compiled.update(i, b.clone(False))],
        [batches, [plain(b) for b in batches], [b.clone() for b in batches]],
        args.warmup_updates, torch.cuda.synchronize if torch.device(config.device).type == "cuda" else lambda: None)
    return Row(task, backend, size, loop, update_only, bare_ups, compiled_ups)


def guarded(task: str, backend: str, size: str, args: argparse.Namespace) -> Row:
    """A failed cell becomes an error row instead of ending the benchmark."""
    try:
        return measure(task, backend, size, args)
    except Exception as err:  # noqa: BLE001 - one broken backend must not hide the other rows
        message = f"{type(err).__name__}: {err}".splitlines()[0]
        print(f"  error: {message}", file=sys.stderr)
        return Row(task, backend, size, error=message)


# -------------------------------------------------------------------------------------- table
def markdown_table(rows: Sequence[Row]) -> str:
    """The rows as a GitHub markdown table."""
    header = [
        "task", "backend", "networks, batch", "loop frames/s", "loop frames/s w/o updates", "loop updates/s",
        "update-only updates/s", "bare-PyTorch updates/s", "compiled updates/s", "update-only / bare",
        "loop / bare", "compiled / bare", "torch threads after loop",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * 10) + "|"]
    for row in rows:
        if row.error or row.loop is None:
            cells = [f"error: {row.error}".replace("|", "\\|")] + ["-"] * 9
        else:
            cells = [
                f"{row.loop.fps:,.0f}", f"{row.loop.collect_fps:,.0f}", f"{row.loop.ups:,.0f}",
                f"{row.update_only_ups:,.0f}", f"{row.bare_ups:,.0f}", f"{row.compiled_ups:,.0f}",
                f"{row.update_only_ups / row.bare_ups:.2f}", f"{row.loop.ups / row.bare_ups:.2f}",
                f"{row.compiled_ups / row.bare_ups:.2f}", str(row.loop.threads_after),
            ]
        depth, width, batch = SIZES[row.size]
        lines.append("| " + " | ".join([row.task, row.backend, f"{row.size}: {depth}x{width}, {batch}", *cells]) + " |")
    return "\n".join(lines)


def machine_line(args: argparse.Namespace) -> str:
    return (
        f"{machine_prefix(args.threads)}. Loop: {args.total_frames} frames "
        f"({args.warmup_frames} warmup) over {args.num_envs} envs, {args.updates_per_batch} updates per "
        f"{args.frames_per_batch} frames, one greedy eval of {args.eval_episodes} episodes at frame 0. "
        f"Update-only, bare and compiled: {args.updates} updates each, taking turns, after "
        f"{args.warmup_updates} untimed (the compilation among them). Device: {args.device} (VMAS cells)."
    )


# --------------------------------------------------------------------------------------- main
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_task_arguments(parser, ["speaker_listener"])
    parser.add_argument("--total-frames", type=int, default=3_000)
    parser.add_argument("--warmup-frames", type=int, default=500, help="random-action frames before updates start")
    parser.add_argument("--frames-per-batch", type=int, default=250)
    parser.add_argument("--updates-per-batch", type=int, default=250)
    parser.add_argument("--num-envs", type=int, default=10)
    parser.add_argument("--eval-episodes", type=int, default=10, help="episodes of the loop's greedy eval")
    parser.add_argument("--updates", type=int, default=500, help="timed updates of each contender")
    parser.add_argument("--warmup-updates", type=int, default=20,
                        help="untimed updates before the timed ones "
                             "(at least 2: the compiled loss compiles at its second)")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", help="where VMAS and the networks run: cpu | cuda (mpe2: cpu)")
    parser.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES),
                        help="network sizes: thesis (4x200, batch 100), quick (3x128, batch 256)")
    args = parser.parse_args(argv)
    if args.warmup_updates > args.updates:
        parser.error("--warmup-updates may not exceed --updates (warm-up reuses the timed batches)")
    if args.warmup_updates < 2:
        parser.error("--warmup-updates must be at least 2: the compiled loss compiles at its second update, untimed")
    return args


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines go to stdout, under the table
    rows = [guarded(task, backend, size, args)
            for task in args.tasks for backend in args.backends for size in args.sizes]
    print(markdown_table(rows))
    print()
    print(machine_line(args))
    print(summary_line(rows))


def summary_line(rows: list[Row]) -> str:
    """``summary: update/bare=R loop/bare=L compiled/bare=C`` for the thesis-size speaker-listener
    VMAS cell (the first measured cell if that one was not asked for), for a script to read."""
    cells = [r for r in rows if r.error is None and r.loop is not None]
    wanted = ("speaker_listener", "vmas", "thesis")
    cell = next((r for r in cells if (r.task, r.backend, r.size) == wanted), cells[0] if cells else None)
    if cell is None:
        return "summary: update/bare=nan loop/bare=nan compiled/bare=nan"
    return (f"summary: update/bare={cell.update_only_ups / cell.bare_ups:.2f} "
            f"loop/bare={cell.loop.ups / cell.bare_ups:.2f} "
            f"compiled/bare={cell.compiled_ups / cell.bare_ups:.2f}")


if __name__ == "__main__":
    main()

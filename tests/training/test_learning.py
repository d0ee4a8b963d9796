"""Training trains: the update moves what it should, as often as it should, within the clip.

The loop's plumbing tests (resume, boundaries) pass just as well with an update that never steps
the actor or a clip that never clips; these tests would not.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict
from torch.nn.utils import clip_grad_norm_

from tests.training.conftest import TINY
from vom_torchrl.modules import make_actor, make_critic
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.policy_learners import td3_learner

OBS, HEAD = 6, 5


def _learner(config: TrainConfig):
    torch.manual_seed(0)
    return td3_learner(config, make_actor(OBS, [HEAD], depth=2, width=16), make_critic(OBS, HEAD, depth=2, width=16))


def _batch(seed: int, scale: float = 1.0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        ("agent", "observation"): scale * torch.randn(32, 1, OBS, generator=g),
        ("agent", "action"): torch.eye(HEAD)[torch.randint(HEAD, (32, 1), generator=g)],
        ("next", "agent", "observation"): scale * torch.randn(32, 1, OBS, generator=g),
        ("next", "agent", "reward"): scale * torch.randn(32, 1, 1, generator=g),
        ("next", "done"): torch.rand(32, 1, generator=g) < 0.2,
        ("next", "terminated"): torch.rand(32, 1, generator=g) < 0.1,
    }, [32])


def _snapshot(params) -> dict:
    return {k: v.detach().clone() for k, v in params.items(True, True)}


def _moved(before: dict, params) -> bool:
    return any(not torch.equal(before[k], v) for k, v in params.items(True, True))


@pytest.mark.parametrize("every", [1, 3])
def test_actor_steps_every_k_updates_and_critics_every_update(every: int) -> None:
    """``actor_update_every = k``: of updates 0..8 the actor moves at 0, k, 2k, ... (9 / k of
    them), the critics at every one, and the target networks follow (soft update) every time."""
    config = replace(TrainConfig(**TINY), actor_update_every=every)
    learner = _learner(config)
    loss = learner.loss
    actor_moves, critic_moves, target_moves = [], [], []
    for i in range(9):
        actor, critic = _snapshot(loss.actor_network_params), _snapshot(loss.qvalue_network_params)
        target = _snapshot(loss.target_qvalue_network_params)
        learner.update(i, _batch(i))
        actor_moves.append(_moved(actor, loss.actor_network_params))
        critic_moves.append(_moved(critic, loss.qvalue_network_params))
        target_moves.append(_moved(target, loss.target_qvalue_network_params))
    assert actor_moves == [i % every == 0 for i in range(9)]
    assert sum(actor_moves) == 9 // every
    assert all(critic_moves) and all(target_moves)


def test_gradient_clipping_bounds_each_networks_gradient_norm() -> None:
    """With rewards and observations scaled up, the raw gradients are far above ``grad_clip``; after
    an update the gradients that were stepped have norm ``grad_clip`` (the clip is applied)."""
    config = replace(TrainConfig(**TINY), grad_clip=0.01)
    learner = _learner(config)
    batch = _batch(0, scale=30.0)
    raw = _learner(config)  # same initial weights: the unclipped gradient norms
    torch.manual_seed(1)
    out = raw.loss(batch)
    (out["loss_qvalue"] + out["loss_actor"]).backward()
    raw_critic = clip_grad_norm_(raw.optimisers["critic"].param_groups[0]["params"], float("inf"))
    raw_actor = clip_grad_norm_(raw.optimisers["actor"].param_groups[0]["params"], float("inf"))
    assert raw_critic > 10 * config.grad_clip and raw_actor > 10 * config.grad_clip  # both would be clipped
    torch.manual_seed(1)
    learner.update(0, batch)
    for opt in learner.optimisers.values():
        grads = [p.grad for p in opt.param_groups[0]["params"] if p.grad is not None]
        assert torch.linalg.vector_norm(torch.stack([g.norm() for g in grads])) == pytest.approx(config.grad_clip,
                                                                                                 rel=1e-3)


def test_updates_lower_the_critic_error_on_a_fixed_batch() -> None:
    """Sixty updates on one batch fit its TD targets better: the critics learn at all."""
    config = replace(TrainConfig(**TINY), lr_critic=3e-3)
    learner = _learner(config)
    batch = _batch(0)
    first = learner.update(0, batch)["loss_qvalue"]
    for i in range(1, 60):
        last = learner.update(i, batch)["loss_qvalue"]
    assert last < 0.5 * first


@pytest.mark.slow
def test_oracle_id_learner_beats_the_random_learner_over_three_seeds(tmp_path) -> None:
    """A data-rich schedule (50 sub-environments, 1,000 updates over 6k frames) takes the oracle-id
    listener far past the random learner on ``cyclic3`` for every seed (measured margins 13.7,
    22.7 and 17.3 for seeds 0-2; 18.2, 22.6 and 17.8 at 10k frames): a loop that updated nothing,
    or the wrong sign, would not."""
    from vom_torchrl.train.run import train

    margins = []
    for seed in range(3):
        config = TrainConfig(variant="oracle_id", pool="cyclic3", seed=seed, num_envs=50, total_frames=6_000,
                             frames_per_batch=500, warmup_frames=1_000, updates_per_batch=100, batch_size=128,
                             replay_capacity=10_000, depth=2, width=64, gamma=0.9, lr_actor=1e-3, lr_critic=1e-3,
                             eval_every=6_000, eval_episodes=60, checkpoint_every=6_000, progress=False,
                             run_dir=str(tmp_path / f"oracle-{seed}"))
        learned = train(config).final_eval["eval/return_mean"]
        floor = train(replace(config, variant="random", run_dir=str(tmp_path / f"random-{seed}")))
        margins.append(learned - floor.final_eval["eval/return_mean"])
    assert min(margins) > 8 and sum(margins) / 3 > 12, margins

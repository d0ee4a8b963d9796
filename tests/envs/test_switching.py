"""Switching opponents: ``switch_prob = 0`` is today's env bit for bit, ``1`` redraws every step by
the pool's probabilities, and the redraws follow the env's seed."""

from __future__ import annotations

import pytest
import torch

from vom_torchrl.envs.make_env import make_env
from vom_torchrl.errors import VomError


def _rollout(switch_prob: float, seed: int = 0, **kwargs) -> torch.Tensor:
    env = make_env("speaker_listener", "vmas", 64, "cyclic3", seed=seed, switch_prob=switch_prob, **kwargs)
    env.set_seed(seed)
    torch.manual_seed(seed)
    return env.rollout(25, break_when_any_done=False)


def test_no_switching_is_todays_env_bit_for_bit() -> None:
    today = make_env("speaker_listener", "vmas", 64, "cyclic3", seed=0)
    today.set_seed(0)
    torch.manual_seed(0)
    expected = today.rollout(25, break_when_any_done=False)
    found = _rollout(0.0)
    assert all(torch.equal(found[k], expected[k]) for k in expected.keys(True, True))
    ids = found["opponent_id"]
    assert torch.equal(ids, ids[:, :1].expand_as(ids))  # one member per episode


def test_switching_every_step_redraws_by_the_pools_probabilities() -> None:
    """p = 1 with probabilities (0.6, 0.3, 0.1): over 64 x 24 redraws each member's share is within
    0.04 of its probability (about four standard errors), and consecutive ids differ often."""
    ids = _rollout(1.0, opponent_probs=[0.6, 0.3, 0.1])["next", "opponent_id"].flatten()
    shares = torch.bincount(ids, minlength=3).float() / ids.numel()
    assert torch.allclose(shares, torch.tensor([0.6, 0.3, 0.1]), atol=0.04), shares
    per_env = _rollout(1.0)["next", "opponent_id"].squeeze(-1)
    assert (per_env[:, 1:] != per_env[:, :-1]).float().mean() > 0.5  # uniform over 3: 2/3 change


def test_the_redraws_follow_the_seed() -> None:
    a, b, c = (_rollout(0.1, seed=s)["next", "opponent_id"] for s in (3, 3, 4))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert 0 < (a[:, 1:] != a[:, :-1]).float().mean() < 0.2  # about 0.1 * 2/3 of steps switch


@pytest.mark.parametrize("p", [-0.1, 1.5])
def test_a_probability_outside_zero_one_is_refused(p: float) -> None:
    with pytest.raises(VomError, match="switch_prob must be in"):
        make_env("speaker_listener", "vmas", 4, "cyclic3", switch_prob=p)

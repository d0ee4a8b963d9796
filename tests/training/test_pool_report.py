"""Judging pools: the acceptance bar and member agreement, on pools whose answers are known by hand."""

from __future__ import annotations

import re

import pytest
import torch

from vom_torchrl.evaluation.metrics import action_agreement
from vom_torchrl.opponents import OpponentPool
from vom_torchrl.pretraining.report import MAX_AGREEMENT, acceptance, pool_agreement
from vom_torchrl.opponents.scripted import N_COLOURS, OVERLAPPING_CODES
from vom_torchrl.pretraining import report as pool_report
from vom_torchrl.tasks import get_task

SPEAKER_LISTENER = get_task("speaker_listener")


def _speakers(*codes: tuple[int, int, int]) -> OpponentPool:
    members = [{"id": i, "description": "test speaker"} for i in range(len(codes))]
    return OpponentPool(SPEAKER_LISTENER, "speaker_code", {"code": torch.tensor(codes)}, members, "test", name="test")


def test_action_agreement_counts_a_step_only_when_every_head_agrees() -> None:
    # member 0 and 1 share the first head at every step but the second head only at step 0
    actions = torch.tensor([[[1, 0], [1, 0], [0, 1]],
                            [[1, 0], [1, 1], [0, 0]],
                            [[0, 0], [0, 0], [0, 0]]])  # [M=3, N=3, 2]
    expected = torch.tensor([[1, 1 / 3, 0], [1 / 3, 1, 1 / 3], [0, 1 / 3, 1]])
    assert torch.allclose(action_agreement(actions), expected)


def test_action_agreement_wants_members_and_at_least_one_step() -> None:
    from vom_torchrl.errors import VomError

    assert torch.equal(action_agreement(torch.tensor([[1, 2], [1, 3]])), torch.tensor([[1.0, 0.5], [0.5, 1.0]]))
    assert torch.equal(action_agreement(torch.tensor([[4], [4]])), torch.ones(2, 2))  # [M, N = 1]
    for bad in (torch.zeros(3), torch.zeros(2, 0, 5)):
        with pytest.raises(VomError, match=re.escape(f"needs actions [M, N, ...] with N >= 1, got {list(bad.shape)}")):
            action_agreement(bad)


def test_speaker_agreement_is_the_share_of_steps_whose_colour_both_codes_map_alike() -> None:
    """Codes agreeing on red only agree on exactly the steps whose goal is red."""
    pool = _speakers((0, 1, 2), (0, 2, 1), (0, 1, 2))
    result = pool_agreement(pool, episodes=12)
    obs = pool_report.shared_observations(pool, episodes=12)
    red = (obs[:, 0].argmax(-1) == 0).float().mean().item()  # the share of steps whose goal colour is red
    matrix = torch.tensor(result["matrix"])
    assert matrix[0, 1] == pytest.approx(red, abs=1e-3) and matrix[1, 2] == pytest.approx(red, abs=1e-3)
    assert matrix[0, 2] == 1.0  # identical codes: one opponent twice
    assert result["max"] == 1.0 and not result["distinct"]
    assert result["observations"] == 12 * 25


def test_two_codes_that_never_agree_are_distinct() -> None:
    result = pool_agreement(_speakers((0, 1, 2), (1, 2, 0)), episodes=6)
    assert result["max"] == 0.0 and result["mean"] == 0.0 and result["distinct"]


def test_overlapping_codes_overlap_as_the_thesis_speakers_do() -> None:
    """Pairwise different, each decodable, and for every colour some speakers send the same symbol."""
    codes = [tuple(c) for c in OVERLAPPING_CODES]
    assert len(codes) == 5 and len(set(codes)) == 5
    assert all(len(set(code)) == N_COLOURS for code in codes)  # injective: a told listener can decode
    for colour in range(N_COLOURS):
        said = [code[colour] for code in codes]
        assert len(set(said)) < len(said), f"colour {colour}: no two speakers share a symbol"
    pool = OpponentPool.shipped(SPEAKER_LISTENER, "overlapping")
    result = pool_agreement(pool)
    assert 0.0 < result["mean"] and result["max"] <= MAX_AGREEMENT and result["distinct"]


def test_acceptance_bar_is_half_the_random_to_scripted_gap(monkeypatch: pytest.MonkeyPatch) -> None:
    """A member exactly at the bar passes, one just under it fails, whatever the scripted pool's sign."""
    returns = {"scripted": [-20.0, -30.0], "random": [-50.0, -50.0]}

    def fake_team_return(pool, backend="vmas", episodes=200, seed=7):
        return returns.get(pool.name, returns["candidate"])

    monkeypatch.setattr(pool_report, "team_return", fake_team_return)
    candidate = OpponentPool.shipped(get_task("spread")).subset([0, 1])
    candidate.name = "candidate"
    returns["candidate"] = [-37.5, -10.0]  # bar: -50 + 0.5 * (-25 + 50) = -37.5
    verdict = acceptance(candidate)
    assert verdict["threshold"] == pytest.approx(-37.5) and verdict["accepted"]
    returns["candidate"] = [-37.6, -10.0]
    assert not acceptance(candidate)["accepted"]


def test_thesis_pool_alias() -> None:
    """``thesis`` names the overlapping speakers on speaker-listener, the learned teams elsewhere."""
    pool = OpponentPool.shipped(SPEAKER_LISTENER, "thesis")
    assert pool.name == "overlapping" and torch.equal(pool.params["code"], torch.tensor(OVERLAPPING_CODES))


@pytest.mark.parametrize("task", ["double_speaker_listener", "predator_prey", "spread"])
def test_shipped_learned_pools_were_accepted_and_differ(task: str) -> None:
    pool = OpponentPool.shipped(get_task(task), "thesis")
    assert pool.name == "maddpg" and len(pool) == 5
    report = pool.report
    assert report["acceptance"]["accepted"] and report["agreement"]["distinct"]
    assert all(m["frames"] > 0 and m["wall_clock_s"] > 0 and m["command"].startswith("vom pretrain-pool")
               for m in pool.members)
    if task == "double_speaker_listener":  # the members speak the thesis's overlapping codes
        assert torch.equal(pool.params["code"], torch.tensor(OVERLAPPING_CODES))

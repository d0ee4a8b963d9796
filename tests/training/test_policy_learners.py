"""The learner's loss is one config key: the registry, TorchRL's discrete SAC, and the update mechanism."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from vom_torchrl.errors import VomError
from vom_torchrl.pretraining.references import reference_returns
from vom_torchrl.train.run import learner_setup, train
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.learner import Learner, OptimiserGroup
from vom_torchrl.training.policy_learners import LEARNERS, register_learner


def test_both_learners_are_registered_and_a_duplicate_is_refused() -> None:
    assert {"gumbel_td3", "discrete_sac"} <= set(LEARNERS)
    with pytest.raises(VomError, match="a learner named 'gumbel_td3' is registered already"):
        register_learner("gumbel_td3")(lambda config, spec, context: None)


def test_unknown_learner_and_two_heads_are_refused(tiny) -> None:
    with pytest.raises(VomError, match="unknown learner 'ppo'; known learners: gumbel_td3, discrete_sac"):
        train(tiny(learner="ppo"))
    with pytest.raises(VomError, match="discrete_sac acts with one categorical head; "
                                       "double_speaker_listener has heads"):
        learner_setup(tiny(task="double_speaker_listener", learner="discrete_sac"))


@pytest.mark.slow
def test_discrete_sac_has_an_optimiser_per_term_and_resumes_exactly(tiny, tmp_path) -> None:
    """Actor, critics and temperature each step their own terms; a resumed run ends where a straight one does."""
    setup = learner_setup(tiny(learner="discrete_sac", variant="oracle_id", pool="cyclic3"))
    assert {g.name: g.loss_keys for g in setup.learner.groups} == {
        "critic": ("loss_qvalue",), "actor": ("loss_actor",), "alpha": ("loss_alpha",)}
    straight = train(tiny(learner="discrete_sac", run_dir=str(tmp_path / "a")))
    train(tiny(learner="discrete_sac", run_dir=str(tmp_path / "b"), total_frames=200))
    resumed = train(tiny(learner="discrete_sac", run_dir=str(tmp_path / "b")), resume=True)
    a = torch.load(straight.run_dir / "checkpoint.pt", weights_only=True)["learners"]["policy"]
    b = torch.load(resumed.run_dir / "checkpoint.pt", weights_only=True)["learners"]["policy"]
    assert all(torch.equal(a["loss"][k], b["loss"][k]) for k in a["loss"])
    assert set(a["optimisers"]) == {"critic", "actor", "alpha"}


def test_a_loss_term_without_an_optimiser_is_refused(tiny) -> None:
    """A ``loss_*`` term no group owns would never train: the first update says so."""
    learner = learner_setup(tiny()).learner
    critic_only = Learner("policy", learner.loss, learner.groups[:1], learner.replay, learner.ready)
    out = TensorDict({"loss_actor": torch.zeros(()), "loss_qvalue": torch.zeros(()), "pred_value": torch.zeros(())}, [])
    with pytest.raises(VomError, match="loss_actor belong to no optimiser group"):
        critic_only.check_terms(out)
    assert learner.check_terms(out) == ["loss_actor", "loss_qvalue"]


def test_a_term_in_two_groups_is_refused() -> None:
    p = torch.nn.Parameter(torch.zeros(1))
    groups = [OptimiserGroup("a", ("loss_x",), [p], 1e-3, 1.0), OptimiserGroup("b", ("loss_x",), [p], 1e-3, 1.0)]
    with pytest.raises(VomError, match="loss_x belongs to groups 'a' and 'b'"):
        Learner("test", None, groups, None, lambda frames: True)


@pytest.mark.slow
def test_discrete_sac_learns_oracle_id_speaker_listener_past_the_centroid_listener(tmp_path) -> None:
    """The registry's second learner is a real one: told the speaker's id, TorchRL's discrete SAC
    reads the three ``cyclic3`` codes and beats the best listener that cannot. At learning rates of
    3e-3, 50k frames end at -11.13 against the centroid listener's -12.94 (60k at -9.92; at 1e-3,
    60k frames end at -13.10, and 100k were needed)."""
    config = TrainConfig(variant="oracle_id", pool="cyclic3", learner="discrete_sac", num_envs=100,
                         total_frames=50_000, frames_per_batch=2_500, warmup_frames=2_500, updates_per_batch=125,
                         batch_size=256, replay_capacity=100_000, depth=3, width=128, gamma=0.9, lr_actor=3e-3,
                         lr_critic=3e-3, eval_every=50_000, eval_episodes=60, checkpoint_every=50_000,
                         progress=False, run_dir=str(tmp_path / "sac"))
    result = train(config)
    centroid = reference_returns(config)["centroid listener"]
    assert result.final_eval["eval/return_mean"] > centroid + 0.5, (result.final_eval, centroid)


class _Recording(torch.nn.Module):
    """A loss that records the update indices its optimiser group was asked about, and goes
    non-finite on the call ``bad_call`` (counting from 0)."""

    def __init__(self, bad_call: int | None = None) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(torch.ones(()))
        self.calls, self.bad_call = 0, bad_call

    def forward(self, batch: TensorDict) -> TensorDict:
        value = self.weight * (float("nan") if self.calls == self.bad_call else 1.0)
        self.calls += 1
        return TensorDict({"loss_x": value}, [])


class _Replay:
    def sample(self) -> TensorDict:
        return TensorDict({}, [])


def _recording_learner(name: str, every: int, bad_call: int | None = None) -> tuple[Learner, list[int]]:
    loss = _Recording(bad_call)
    group = OptimiserGroup(name, ("loss_x",), [loss.weight], 1e-3, 1.0)
    seen: list[int] = []
    group.due = lambda index: seen.append(index) or True  # the learner's own update numbers
    return Learner(name, loss, [group], _Replay(), lambda frames: True, every=every), seen


def test_a_learner_updates_every_n_of_the_loops_updates() -> None:
    """``every``: the learner runs at the loop's updates divisible by it (its own numbers are
    ``index // every``); the loop's non-finite stop names the loop's update, not the learner's."""
    from vom_torchrl.training.loop import update_learners

    policy, policy_seen = _recording_learner("policy", every=1)
    aux, aux_seen = _recording_learner("aux", every=3)
    metrics = update_learners([policy, aux], first_update=5, count=7)  # loop updates 5..11
    assert policy_seen == list(range(5, 12))
    assert aux_seen == [2, 3]  # loop updates 6 and 9
    assert policy.loss.calls == 7 and aux.loss.calls == 2 and "aux/loss_x" in metrics
    assert update_learners([aux], first_update=10, count=2) == {}  # updates 10, 11: none due
    bad, _ = _recording_learner("aux", every=4, bad_call=1)
    with pytest.raises(VomError, match=r"non-finite loss_x of the aux learner \(nan\) at update 8;"):
        update_learners([bad], first_update=3, count=9)  # due at 4 and 8: the second goes nan
    with pytest.raises(VomError, match="learner 'aux': every must be at least 1, got 0"):
        _recording_learner("aux", every=0)

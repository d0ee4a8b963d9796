"""GumbelTD3Loss in TorchRL's own test pattern, plus a problem small enough to learn in seconds."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from vom_torchrl.errors import VomError
from vom_torchrl.modules import make_actor, make_critic
from vom_torchrl.objectives import GumbelTD3Loss

OBS, GAMMA = 6, 0.9


def _loss(heads=(5,), **kwargs) -> GumbelTD3Loss:
    torch.manual_seed(0)
    actor = make_actor(OBS, heads, depth=2, width=16)
    critic = make_critic(OBS, sum(heads), depth=2, width=16)
    loss = GumbelTD3Loss(actor, critic, **kwargs)
    loss.make_value_estimator(gamma=GAMMA)
    return loss


def _data(batch: int = 16, heads=(5,), seed: int = 1) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    action = torch.cat([torch.eye(h)[torch.randint(h, (batch, 1), generator=g)] for h in heads], -1)
    return TensorDict(
        {
            ("agent", "observation"): torch.randn(batch, 1, OBS, generator=g),
            ("agent", "action"): action,
            ("next", "agent", "observation"): torch.randn(batch, 1, OBS, generator=g),
            ("next", "agent", "reward"): torch.randn(batch, 1, 1, generator=g),
            ("next", "done"): torch.rand(batch, 1, generator=g) < 0.2,
            ("next", "terminated"): torch.zeros(batch, 1, dtype=torch.bool),
        },
        [batch],
    )


def _seeded(loss: GumbelTD3Loss, data: TensorDict, seed: int = 0) -> TensorDict:
    """The loss's output from a fixed seed: two losses compared see the same Gumbel noise."""
    torch.manual_seed(seed)
    return loss(data)


def _grads(params) -> dict:
    return {k: v.grad for k, v in params.items(True, True) if v.grad is not None and v.grad.abs().sum() > 0}


def test_actor_loss_leaves_critics_alone() -> None:
    loss = _loss()
    loss(_data())["loss_actor"].backward()
    assert _grads(loss.actor_network_params)
    assert not _grads(loss.qvalue_network_params)
    assert not _grads(loss.target_actor_network_params) and not _grads(loss.target_qvalue_network_params)


def test_critic_loss_leaves_actor_alone() -> None:
    loss = _loss()
    loss(_data())["loss_qvalue"].backward()
    assert _grads(loss.qvalue_network_params)
    assert not _grads(loss.actor_network_params)
    assert not _grads(loss.target_actor_network_params) and not _grads(loss.target_qvalue_network_params)


def test_input_gains_only_the_td_error() -> None:
    """The loss writes each sample's TD error where a prioritised replay reads it, and nothing else."""
    loss = _loss()
    data = _data()
    before = data.clone()
    out = loss(data)
    assert set(data.keys(True, True)) == set(before.keys(True, True)) | {"td_error"}
    assert (data.exclude("td_error") == before).all()
    assert out["td_error"].shape == (16,) and torch.equal(data["td_error"], out["td_error"])


def test_twin_critics_with_min_target() -> None:
    loss = _loss(normalize_rewards=False)
    data = _data()
    q = loss.qvalue_network_params
    assert not torch.equal(q["module", "net", "0", "weight"][0], q["module", "net", "0", "weight"][1])
    torch.manual_seed(5)
    target = loss(data)["target_value"]
    # recompute by hand with the same Gumbel noise
    torch.manual_seed(5)
    loss.actor_loss(data)  # consume the actor-loss sample as forward does
    next_td = data["next"].clone()
    next_td.update(loss._act(next_td, loss.target_actor_network_params))
    q_next = loss._critics(next_td, loss.target_qvalue_network_params).min(0).values
    expected = data["next", "agent", "reward"].squeeze(-1) + GAMMA * q_next * (~data["next", "terminated"]).float()
    assert torch.allclose(target, expected.mean())


def test_reward_normalisation_makes_targets_scale_free() -> None:
    loss = _loss()
    data, scaled = _data(), _data()
    scaled["next", "agent", "reward"] = 100 * scaled["next", "agent", "reward"] + 7
    torch.manual_seed(3)
    a = loss(data)["loss_qvalue"]
    torch.manual_seed(3)
    b = loss(scaled)["loss_qvalue"]
    assert torch.allclose(a, b, atol=1e-4)


def test_logit_regulariser() -> None:
    plain, regularised = _loss(logit_regularization=0.0), _loss(logit_regularization=0.5)
    data = _data()
    torch.manual_seed(0)
    out = regularised(data)
    logits = regularised._act(data, regularised.actor_network_params)["agent", "logits"]
    assert torch.allclose(out["logit_penalty"], 0.5 * logits.pow(2).mean())
    torch.manual_seed(0)
    assert torch.allclose(out["loss_actor"] - out["logit_penalty"], plain(data)["loss_actor"])


def test_two_heads() -> None:
    loss = _loss(heads=(5, 5))
    out = loss(_data(heads=(5, 5)))
    assert torch.isfinite(out["loss_actor"]) and torch.isfinite(out["loss_qvalue"])
    action = loss._act(_data(heads=(5, 5)), loss.actor_network_params)["agent", "action"]
    assert (action[..., :5].sum(-1) == 1).all() and (action[..., 5:].sum(-1) == 1).all()


def test_set_keys() -> None:
    loss = _loss()
    data = _data()
    data.rename_key_(("next", "agent", "reward"), ("next", "agent", "bonus"))
    loss.set_keys(reward=("agent", "bonus"))
    assert ("next", "agent", "bonus") in loss.in_keys
    assert torch.isfinite(loss(data)["loss_qvalue"])
    with pytest.raises(ValueError):
        loss.set_keys(no_such_key="x")


def test_state_dict_round_trip() -> None:
    loss = _loss()
    SoftUpdate(loss, tau=0.5).step()
    other = _loss()
    other.load_state_dict(loss.state_dict())
    data = _data()
    a, b = _seeded(loss, data), _seeded(other, data)
    assert torch.equal(a["loss_actor"], b["loss_actor"]) and torch.equal(a["loss_qvalue"], b["loss_qvalue"])


def test_soft_update_moves_targets() -> None:
    loss = _loss()
    updater = SoftUpdate(loss, tau=0.5)
    with torch.no_grad():
        for p in loss.actor_network_params.values(True, True):
            p.add_(1.0)
    before = loss.target_actor_network_params.clone()
    updater.step()
    after = loss.target_actor_network_params
    assert all(not torch.equal(before[k], after[k]) for k in before.keys(True, True))


def test_needs_a_value_estimator() -> None:
    actor, critic = make_actor(OBS, [5], depth=1), make_critic(OBS, 5, depth=1)
    with pytest.raises(VomError, match="make_value_estimator"):
        GumbelTD3Loss(actor, critic)(_data())


@pytest.mark.slow
def test_learns_a_contextual_bandit_in_seconds() -> None:
    """Three states (one-hot), the right action is the state's index; one-step episodes."""
    torch.manual_seed(0)
    actor, critic = make_actor(3, [3], depth=2, width=32), make_critic(3, 3, depth=2, width=32)
    loss = GumbelTD3Loss(actor, critic, logit_regularization=1e-3)
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.05)
    opt_actor = torch.optim.Adam(loss.actor_network_params.values(True, True), lr=1e-2)
    opt_critic = torch.optim.Adam(loss.qvalue_network_params.values(True, True), lr=1e-2)
    for _ in range(300):
        state = torch.randint(3, (64, 1))
        action = torch.randint(3, (64, 1))
        data = TensorDict(
            {
                ("agent", "observation"): torch.eye(3)[state],
                ("agent", "action"): torch.eye(3)[action],
                ("next", "agent", "observation"): torch.eye(3)[state],
                ("next", "agent", "reward"): (state == action).float()[..., None],
                ("next", "done"): torch.ones(64, 1, dtype=torch.bool),
                ("next", "terminated"): torch.ones(64, 1, dtype=torch.bool),
            },
            [64],
        )
        out = loss(data)
        opt_actor.zero_grad()
        opt_critic.zero_grad()
        (out["loss_actor"] + out["loss_qvalue"]).backward()
        opt_actor.step()
        opt_critic.step()
        updater.step()
    greedy = loss._act(TensorDict({("agent", "observation"): torch.eye(3)[:, None]}, [3]), loss.actor_network_params)
    assert greedy["agent", "logits"].argmax(-1).flatten().tolist() == [0, 1, 2]


# ------------------------------------------------------------------------------- TorchRL conformance
@pytest.mark.parametrize("estimator", ["TD0", "TD1", "TDLambda", "class", "instance"])
def test_make_value_estimator_takes_every_estimator_type_and_returns_self(estimator: str) -> None:
    """As TorchRL's losses: a ``ValueEstimators`` member, an estimator class, or an instance."""
    from torchrl.objectives import ValueEstimators
    from torchrl.objectives.value import TD0Estimator

    torch.manual_seed(0)
    loss = GumbelTD3Loss(make_actor(OBS, (5,), depth=2, width=16), make_critic(OBS, 5, depth=2, width=16))
    if estimator == "class":
        returned = loss.make_value_estimator(TD0Estimator, gamma=GAMMA, value_network=None)
    elif estimator == "instance":
        returned = loss.make_value_estimator(TD0Estimator(gamma=GAMMA, value_network=None))
    else:
        returned = loss.make_value_estimator(getattr(ValueEstimators, estimator), gamma=GAMMA)
    assert returned is loss
    out = loss(_data())
    assert torch.isfinite(out["loss_qvalue"]) and torch.isfinite(out["loss_actor"])


@pytest.mark.parametrize("estimator", ["TD0", "TDLambda"])
def test_renamed_keys_reach_the_value_estimator(estimator: str) -> None:
    """``set_keys`` renames the reward and the flags for the loss and for its value estimator alike:
    the same data under other names gives the same losses (TD(lambda) reads ``done`` too)."""
    from torchrl.objectives import ValueEstimators

    data = _data()
    renamed = data.clone()
    renamed.rename_key_(("next", "agent", "reward"), ("next", "agent", "payoff"))
    renamed.rename_key_(("next", "done"), ("next", "finished"))
    renamed.rename_key_(("next", "terminated"), ("next", "ended"))
    plain, other = _loss(), _loss()
    for loss in (plain, other):
        loss.make_value_estimator(getattr(ValueEstimators, estimator), gamma=GAMMA)
    other.set_keys(reward=("agent", "payoff"), done="finished", terminated="ended")
    expected, got = _seeded(plain, data), _seeded(other, renamed)
    assert (torch.equal(got["loss_qvalue"], expected["loss_qvalue"])
            and torch.equal(got["target_value"], expected["target_value"]))


def test_the_actor_loss_reads_the_critics_context_from_the_batch() -> None:
    """A context the critic reads but the actor does not write (an opponent embedding) comes from
    the batch: another context, another actor loss, from the same Gumbel noise."""
    context = ("agent", "context")
    torch.manual_seed(0)
    actor = make_actor(OBS, (5,), depth=2, width=16)
    critic = make_critic(OBS, 5, (context,), 3, depth=2, width=16)
    loss = GumbelTD3Loss(actor, critic).make_value_estimator(gamma=GAMMA)
    data = _data()
    data[context] = torch.randn(16, 1, 3)
    data["next", *context] = torch.randn(16, 1, 3)
    first = _seeded(loss, data)["loss_actor"]
    data[context] = data[context] + 1.0
    assert not torch.equal(_seeded(loss, data)["loss_actor"], first)

"""The update's fast paths compute what the general paths compute: the stacked critics (alone and
behind context modules) against vmap over functional copies, the actor's own parameters without
a swap, one foreach lerp against TorchRL's ``SoftUpdate``, the TD(0) target from tensors against
the value estimator's."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from vom_torchrl.modules import make_actor, make_critic
from vom_torchrl.objectives import ForeachSoftUpdate, GumbelTD3Loss


def _loss() -> GumbelTD3Loss:
    torch.manual_seed(0)
    return GumbelTD3Loss(make_actor(6, [3, 2], depth=3, width=16), make_critic(6, 5, depth=3, width=16))


def _batch(n: int = 7) -> TensorDict:
    return TensorDict({("agent", "observation"): torch.randn(n, 1, 6),
                       ("agent", "action"): torch.eye(5)[torch.randint(5, (n, 1))]}, [n])


def test_stacked_critics_equal_vmap_over_copies() -> None:
    loss, batch = _loss(), _batch()
    params = loss.qvalue_network_params
    fast = loss._critics(batch, params)
    vmapped = loss._vmap_qvalue(batch.expand(2, *batch.shape), params).get(("agent", "state_action_value")).squeeze(-1)
    assert fast.shape == (2, 7, 1)
    torch.testing.assert_close(fast, vmapped)
    torch.testing.assert_close(loss._critics(batch, params[:1]), vmapped[:1])  # the actor loss's first critic
    fast.sum().backward()  # the gradient reaches the stacked parameters
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in params.values(True, True))


@pytest.mark.parametrize("which", ["actor_network_params", "target_actor_network_params"])
def test_the_actor_runs_live_and_target_parameters_without_a_swap(which: str) -> None:
    """Also after the target moved: the bound copy holds the target tensors themselves."""
    loss, batch = _loss(), _batch()
    params = getattr(loss, which)
    assert loss._actor_holding(params) is not None  # bound before the parameters move
    with torch.no_grad():
        loss.actor_network_params.apply(lambda p: p.add_(1.0))
    ForeachSoftUpdate(loss, tau=0.3).step()
    torch.manual_seed(1)
    direct = loss._act(batch, params)
    torch.manual_seed(1)
    with params.to_module(loss.actor_network):
        swapped = loss.actor_network(batch.select(*loss.actor_network.in_keys))
    torch.testing.assert_close(direct["agent", "logits"], swapped["agent", "logits"])
    torch.testing.assert_close(direct["agent", "action"], swapped["agent", "action"])
    assert not any("bound" in key for key in loss.state_dict())


def test_foreach_soft_update_moves_targets_as_soft_update_does() -> None:
    ours, theirs = _loss(), _loss()
    updaters = ForeachSoftUpdate(ours, tau=0.1), SoftUpdate(theirs, tau=0.1)
    for step in range(3):
        for loss in (ours, theirs):
            with torch.no_grad():
                torch.manual_seed(step)
                loss.actor_network_params.apply(lambda p: p.add_(torch.randn_like(p)))
                loss.qvalue_network_params.apply(lambda p: p.add_(torch.randn_like(p)))
        for updater in updaters:
            updater.step()
    for name in ("target_actor_network_params", "target_qvalue_network_params"):
        assert (getattr(ours, name) == getattr(theirs, name)).all()


@pytest.mark.parametrize("front", [1, 2])
def test_stacked_critics_behind_context_modules_equal_vmap_over_copies(front: int) -> None:
    """Every variant's critic reads its context through parameter-free modules in front of the
    network (``with_context``); the fast path runs them, then the stacked network."""
    from tensordict.nn import TensorDictSequential

    from vom_torchrl.keys import CONTEXT
    from vom_torchrl.modules.context import EmbeddingContext

    torch.manual_seed(0)
    contexts = ([EmbeddingContext(in_key=("embedding", "z"))]
                + [EmbeddingContext(in_key=("embedding", "z"))] * (front - 1))
    critic = TensorDictSequential(*contexts, make_critic(6, 5, (CONTEXT,), 4, depth=3, width=16))
    loss = GumbelTD3Loss(make_actor(6, [3, 2], (CONTEXT,), 4, depth=3, width=16), critic)
    assert loss._stacked_critic is not None
    batch = _batch().update({("embedding", "z"): torch.randn(7, 4)})
    params = loss.qvalue_network_params
    fast = loss._critics(batch, params)
    vmapped = loss._vmap_qvalue(batch.expand(2, *batch.shape), params).get(("agent", "state_action_value")).squeeze(-1)
    torch.testing.assert_close(fast, vmapped)
    assert CONTEXT not in batch.keys(True)  # the caller's batch is left as it was
    fast.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in params.values(True, True))


def test_a_critic_with_parameters_in_front_is_vmapped() -> None:
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torch import nn

    from vom_torchrl.keys import CONTEXT

    learned = TensorDictModule(nn.Linear(4, 4), in_keys=[("embedding", "z")], out_keys=[CONTEXT])
    critic = TensorDictSequential(learned, make_critic(6, 5, (CONTEXT,), 4, depth=3, width=16))
    loss = GumbelTD3Loss(make_actor(6, [3, 2], depth=3, width=16), critic)
    assert loss._stacked_critic is None


@pytest.mark.parametrize("terminated", [False, True])
def test_the_td0_target_from_tensors_equals_the_estimators(terminated: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """TD(0) is computed from the tensors; the value estimator's own ``value_estimate`` on a
    TensorDict gives the same target, critic loss and gradients."""
    from torchrl.objectives.value import TD0Estimator

    batch = _batch().update({
        ("next", "agent", "observation"): torch.randn(7, 1, 6),
        ("next", "agent", "reward"): torch.randn(7, 1, 1),
        ("next", "done"): torch.full((7, 1), terminated),
        ("next", "terminated"): torch.tensor([[terminated], [False], [True], [False], [False], [True], [False]]),
    })
    results = []
    for general in (False, True):
        loss = _loss().make_value_estimator(gamma=0.9)
        if general:  # not exactly TD0Estimator: the TensorDict path
            monkeypatch.setattr(loss, "_value_estimator", type("Sub", (TD0Estimator,), {})(
                gamma=0.9, value_network=None))
            loss._forward_value_estimator_keys()
        torch.manual_seed(3)
        value, info = loss.value_loss(batch.clone())
        value.backward()
        results.append((value, info["target_value"],
                        [p.grad.clone() for p in loss.qvalue_network_params.values(True, True)]))
    (fast, fast_target, fast_grads), (slow, slow_target, slow_grads) = results
    torch.testing.assert_close(fast, slow)
    torch.testing.assert_close(fast_target, slow_target)
    for a, b in zip(fast_grads, slow_grads):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize("point", [False, True])
def test_the_encoders_plain_torch_paths_give_the_modules_numbers_bit_for_bit(point: bool) -> None:
    """``encode_episodes`` (whole episodes) and ``encode_step`` (one env step from a state, some
    sub-envs resetting) against the TensorDict modules in recurrent and sequential mode; a
    sequence with a second episode start inside it takes the modules' own path."""
    from tensordict import TensorDict
    from torchrl.modules import set_recurrent_mode

    from vom_torchrl.modules.opponent_model import encode_episodes, encode_step, make_recurrent_encoder

    torch.manual_seed(0)
    encoder = make_recurrent_encoder([("agent", "observation"), ("agent", "prev_action")], 18, z_dim=4, width=16,
                                     prefix="enc", depth=4, point=point)
    b, t = 3, 6
    is_init = torch.zeros(b, t, 1, dtype=torch.bool)
    is_init[:, 0] = True
    episodes = TensorDict({("agent", "observation"): torch.randn(b, t, 1, 13),
                           ("agent", "prev_action"): torch.randn(b, t, 1, 5), "is_init": is_init}, [b, t])
    for data in (episodes, episodes.clone().set("is_init", is_init.clone().index_fill_(1, torch.tensor([3]), True))):
        torch.manual_seed(1)
        with set_recurrent_mode(True):
            expected = encoder(data.copy())
        torch.manual_seed(1)
        found = encode_episodes(encoder, data)
        assert set(found.keys(True, True)) == {k for k in encoder.out_keys if k[-1] in ("loc", "scale", "z")}
        for key in found.keys(True, True):
            assert torch.equal(found[key], expected[key]), key
    h, c = torch.randn(b, 1, 16), torch.randn(b, 1, 16)
    step = episodes[:, 2].clone().set("is_init", torch.tensor([[True], [False], [False]]))
    torch.manual_seed(2)
    with set_recurrent_mode(False):
        expected = encoder(step.clone().set(("enc", "h"), h).set(("enc", "c"), c))
    torch.manual_seed(2)
    outputs, h_next, c_next = encode_step(encoder, step, h, c)
    assert all(torch.equal(value, expected[key]) for key, value in outputs.items())
    assert torch.equal(h_next, expected["next", "enc", "h"]) and torch.equal(c_next, expected["next", "enc", "c"])

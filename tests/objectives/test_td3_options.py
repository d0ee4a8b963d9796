"""GumbelTD3Loss's options and axes, where the single-agent formula tests cannot see a mistake:
the thesis's defaults, which networks the target reads when delayed or not, and per-agent values
in a group of several agents (a MADDPG team). Mutation testing found each of these unguarded."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tests.objectives.test_formulas import CHOSEN, GAMMA, HEAD, OBS, _peaked_loss, _q, _transitions
from vom_torchrl.modules import make_actor, make_critic
from vom_torchrl.objectives import GumbelTD3Loss
from vom_torchrl.objectives.td3_gumbel import REWARD_NORM_EPS


def test_defaults_are_the_thesis_and_td3s() -> None:
    """eq. 5.2's weight 1e-3; delayed (target) actor and critics, as TD3."""
    loss = GumbelTD3Loss(make_actor(OBS, [HEAD], depth=2, width=8), make_critic(OBS, HEAD, depth=2, width=8))
    assert loss.logit_regularization == 1e-3 and loss.delay_actor and loss.delay_qvalue and loss.num_qvalue_nets == 2
    assert {("agent", "action"), ("agent", "observation"), ("next", "agent", "reward"), ("next", "done"),
            ("next", "terminated"), ("next", "agent", "observation")} == set(loss.in_keys)


def test_in_keys_name_the_next_context_that_only_the_critics_read() -> None:
    """The inference variant's critics read ``("inference", "z")``, its actor another context: a
    replay that keeps the loss's in_keys must keep the critics' next-state context, or the target
    would be computed from whatever else sits under the context key."""
    from tensordict.nn import TensorDictModule, TensorDictSequential

    from vom_torchrl.modules.context import CONTEXT, EmbeddingContext

    actor = make_actor(OBS, [HEAD], (CONTEXT,), 2, depth=2, width=8)
    critic = make_critic(OBS, HEAD, (CONTEXT,), 2, depth=2, width=8)
    loss = GumbelTD3Loss(TensorDictSequential(EmbeddingContext(in_key=("embedding", "z")), *actor.module),
                         TensorDictSequential(EmbeddingContext(in_key=("inference", "z")), critic))
    assert {("next", "inference", "z"), ("next", "embedding", "z"), ("inference", "z")} <= set(loss.in_keys)
    assert ("next", "agent", "action") not in loss.in_keys  # the target actor writes it
    assert isinstance(critic, TensorDictModule)


def test_target_networks_are_their_own_weights() -> None:
    """A step of the online networks leaves the targets where they were (until a soft update)."""
    loss = _peaked_loss()
    targets = {k: v.clone() for k, v in loss.target_qvalue_network_params.items(True, True)}
    with torch.no_grad():
        for p in loss.qvalue_network_params.values(True, True):
            p.add_(1.0)
    assert all(torch.equal(targets[k], v) for k, v in loss.target_qvalue_network_params.items(True, True))


def _target(loss: GumbelTD3Loss, data: TensorDict) -> torch.Tensor:
    torch.manual_seed(0)
    return loss.value_loss(data)[1]["target_value"]


@pytest.mark.parametrize("network", ["actor", "qvalue"])
def test_a_delayed_loss_bootstraps_from_its_target_networks(network: str) -> None:
    """With delay, moving the *target* network moves the target and moving the online one does not;
    without delay it is the other way round."""
    data = _transitions()
    for delay in (True, False):
        loss = _peaked_loss(normalize_rewards=False, **{f"delay_{network}": delay})
        before = _target(loss, data)
        online = getattr(loss, f"{network}_network_params")
        with torch.no_grad():
            # the actor: move the peak to another action (roll); the critics: shift every weight
            for p in online.values(True, True):
                p.copy_(p.roll(1, 0) if network == "actor" else p + 0.5)
        assert torch.equal(_target(loss, data), before) == delay, f"delay_{network}={delay}"


def test_reward_normalisation_divides_by_std_plus_eps_at_a_tiny_spread() -> None:
    """At a spread of the order of eps, ``std + eps`` and ``std - eps`` give very different targets."""
    loss = _peaked_loss(normalize_rewards=True)
    data = _transitions()
    r = torch.arange(12, dtype=torch.float32) * 1e-6
    data["next", "agent", "reward"] = r.reshape(12, 1, 1)
    normalised = (r - r.mean()) / (r.std() + REWARD_NORM_EPS)
    data["next", "terminated"] = torch.ones(12, 1, dtype=torch.bool)  # no bootstrap: the target is the reward
    assert torch.allclose(_target(loss, data).flatten(), normalised, atol=1e-4)


def test_values_and_targets_keep_one_per_agent_in_a_team() -> None:
    """A group of three agents (each its own per-agent critic input), env-level flags: the target is
    ``r[b, a] + gamma (1 - terminated[b]) min_i Q'_i(o'[b, a], mu'(o'[b, a]))`` for every agent."""
    loss = _peaked_loss(normalize_rewards=False)
    g = torch.Generator().manual_seed(4)
    batch, agents = 6, 3
    terminated = torch.tensor([True, False, False, True, False, False])[:, None]
    data = TensorDict({
        ("agent", "observation"): torch.randn(batch, agents, OBS, generator=g),
        ("agent", "action"): torch.eye(HEAD)[torch.randint(HEAD, (batch, agents), generator=g)],
        ("next", "agent", "observation"): torch.randn(batch, agents, OBS, generator=g),
        ("next", "agent", "reward"): 2 * torch.randn(batch, agents, 1, generator=g),
        ("next", "done"): terminated.clone(), ("next", "terminated"): terminated,
    }, [batch])
    target = _target(loss, data)
    assert target.shape == (batch, agents)
    next_obs = data["next", "agent", "observation"].reshape(-1, OBS)
    chosen = torch.eye(HEAD)[[CHOSEN] * len(next_obs)]
    params = loss.target_qvalue_network_params
    q_next = torch.minimum(_q(params, 0, next_obs, chosen), _q(params, 1, next_obs, chosen)).reshape(batch, agents)
    expected = data["next", "agent", "reward"].squeeze(-1) + GAMMA * (~terminated).float() * q_next
    assert torch.allclose(target, expected, atol=1e-5)
    current = loss.value_loss(data)[1]["pred_value"]
    assert current.shape == (2, batch, agents)  # twins x samples x agents

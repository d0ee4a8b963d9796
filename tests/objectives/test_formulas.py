"""Every loss formula against an independent reference, on random, asymmetric inputs.

The references are ``torch.distributions``, closed forms written out here, or hand-worked numbers;
never the function under test. Points where two plausible formulas agree (N(0, 1), identical
distributions, huge gaps) are avoided on purpose: a test there cannot tell a bug from the maths.
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch.distributions import Normal, kl_divergence

from vom_torchrl.modules import make_actor, make_critic
from vom_torchrl.modules.opponent_model import heads_cross_entropy
from vom_torchrl.objectives import GumbelTD3Loss
from vom_torchrl.objectives.kl import gaussian_kl
from vom_torchrl.objectives.td3_gumbel import REWARD_NORM_EPS
from vom_torchrl.objectives.triplet import inverse_squared_softmax
from vom_torchrl.objectives.vae import previous_step


def _gaussians(seed: int, shape: tuple[int, ...] = (7, 3, 4)) -> tuple[torch.Tensor, ...]:
    """Two Gaussians per entry, far from N(0, 1) and from each other (scales in [0.3, 2.3])."""
    g = torch.Generator().manual_seed(seed)
    loc_q, loc_p = 2 * torch.randn(*shape, generator=g), 2 * torch.randn(*shape, generator=g) + 0.5
    scale_q, scale_p = 0.3 + 2 * torch.rand(*shape, generator=g), 0.3 + 2 * torch.rand(*shape, generator=g)
    return loc_q.double(), scale_q.double(), loc_p.double(), scale_p.double()


# ------------------------------------------------------------------------------------------ KLs
@pytest.mark.parametrize("seed", [0, 1])
def test_gaussian_kl_matches_torch_distributions_in_its_direction(seed: int) -> None:
    """``gaussian_kl(q, p)`` is KL(q || p) (eq. 4.11's mode-seeking direction), summed over z."""
    loc_q, scale_q, loc_p, scale_p = _gaussians(seed)
    ours = gaussian_kl(loc_q, scale_q, loc_p, scale_p)
    forward = kl_divergence(Normal(loc_q, scale_q), Normal(loc_p, scale_p)).sum(-1)
    reverse = kl_divergence(Normal(loc_p, scale_p), Normal(loc_q, scale_q)).sum(-1)
    assert ours.shape == (7, 3)
    assert torch.allclose(ours, forward, rtol=1e-10, atol=1e-10)
    assert (ours - reverse).abs().min() > 1e-3  # the inputs do tell the two directions apart


@pytest.mark.parametrize("seed", [0, 1])
def test_kl_to_standard_normal_matches_torch_distributions(seed: int) -> None:
    """The VAE's ``KL(N(loc, scale) || N(0, I))`` (eq. 4.2), away from the trivial point N(0, 1)."""
    loc, scale, _, _ = _gaussians(seed)
    ours = gaussian_kl(loc, scale, torch.zeros_like(loc), torch.ones_like(scale))
    reference = kl_divergence(Normal(loc, scale), Normal(torch.zeros_like(loc), torch.ones_like(scale))).sum(-1)
    reverse = kl_divergence(Normal(torch.zeros_like(loc), torch.ones_like(scale)), Normal(loc, scale)).sum(-1)
    assert ours.shape == (7, 3)
    assert torch.allclose(ours, reference, rtol=1e-10, atol=1e-10)
    assert (ours - reverse).abs().min() > 1e-3


# -------------------------------------------------------------------------------------- triplet
def test_triplet_term_matches_its_closed_form_at_mid_range_gaps() -> None:
    """eq. 4.4, ``1 / (1 + exp(|z* - z-| - |z* - z+|))^2``, written out with explicit Euclidean norms,
    at gaps of about -2..2 where the sigmoid is far from both 0 and 1."""
    g = torch.Generator().manual_seed(3)
    anchor = torch.randn(40, 5, generator=g, dtype=torch.float64)
    positive = anchor + 0.6 * torch.randn(40, 5, generator=g, dtype=torch.float64)
    negative = anchor + 0.6 * torch.randn(40, 5, generator=g, dtype=torch.float64)
    ours = inverse_squared_softmax(anchor, positive, negative)
    expected = []
    for a, p, n in zip(anchor.tolist(), positive.tolist(), negative.tolist()):
        to_neg = math.sqrt(sum((x - y) ** 2 for x, y in zip(a, n)))
        to_pos = math.sqrt(sum((x - y) ** 2 for x, y in zip(a, p)))
        expected.append(1.0 / (1.0 + math.exp(to_neg - to_pos)) ** 2)
    gaps = [abs(math.log(1 / math.sqrt(e) - 1)) for e in expected]
    assert max(gaps) < 3 and sum(g > 0.3 for g in gaps) > 20  # mid-range, and not all near zero
    assert ours.shape == (40,)
    assert torch.allclose(ours, torch.tensor(expected, dtype=torch.float64), rtol=1e-12)


def test_triplet_term_hand_worked() -> None:
    """One case by hand: |z* - z-| = 5, |z* - z+| = 3 (a 3-4-5 triangle), so d = 1 / (1 + e^2)^2."""
    anchor = torch.tensor([[0.0, 0.0]])
    positive, negative = torch.tensor([[3.0, 0.0]]), torch.tensor([[3.0, 4.0]])
    assert inverse_squared_softmax(anchor, positive, negative).item() == pytest.approx(1 / (1 + math.e ** 2) ** 2)
    # swapping the roles swaps the sign of the gap
    assert inverse_squared_softmax(anchor, negative, positive).item() == pytest.approx(1 / (1 + math.e ** -2) ** 2)


# ---------------------------------------------------------------------------- VAE's previous step
def test_previous_step_shifts_by_one_and_zeroes_every_episode_start() -> None:
    """``o_{t-1}, a_{t-1}`` of eq. 4.3: x[t-1] at t, zero at t = 0 and at a reset inside the window."""
    x = torch.arange(2 * 5 * 3, dtype=torch.float32).reshape(2, 5, 3) + 1  # no zero entries
    is_init = torch.zeros(2, 5, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, 3] = True  # the second sequence holds a second episode from t = 3
    prev = previous_step(x, is_init)
    for b in range(2):
        for t in range(5):
            if bool(is_init[b, t]):
                assert (prev[b, t] == 0).all(), (b, t)
            else:
                assert torch.equal(prev[b, t], x[b, t - 1]), (b, t)


# -------------------------------------------------------------------------- heads cross-entropy
def test_heads_cross_entropy_sums_heads_and_agents_and_averages_steps() -> None:
    """Two agents with heads (3, 2): the loss is the sum over the four (agent, head) pairs of the
    mean over samples of ``-log softmax(logits)[target]``, written out here with exp and log."""
    g = torch.Generator().manual_seed(0)
    heads = [3, 2]
    logits = 2 * torch.randn(6, 10, generator=g, dtype=torch.float64)
    picks = [torch.randint(n, (6,), generator=g) for n in heads * 2]
    target = torch.cat([torch.eye(n, dtype=torch.float64)[p] for n, p in zip(heads * 2, picks)], -1)
    expected, start = 0.0, 0
    for n, pick in zip(heads * 2, picks):
        block = logits[:, start:start + n]
        nll = [-math.log(math.exp(block[i, pick[i]]) / sum(math.exp(v) for v in block[i].tolist())) for i in range(6)]
        expected += sum(nll) / 6
        start += n
    assert heads_cross_entropy(logits, target, heads).item() == pytest.approx(expected, rel=1e-10)


# ---------------------------------------------------------------------------------------- TD3
OBS, HEAD, GAMMA, PEAK, CHOSEN = 6, 5, 0.9, 60.0, 2


def _peaked_loss(**kwargs) -> GumbelTD3Loss:
    """A loss whose online and target actors put logit ``PEAK`` on action ``CHOSEN`` and 0 elsewhere,
    so that even a Gumbel sample picks ``CHOSEN``: the target is then a known function of the
    critics, which the tests evaluate by hand from their weights."""
    torch.manual_seed(0)
    actor, critic = make_actor(OBS, [HEAD], depth=2, width=8), make_critic(OBS, HEAD, depth=2, width=8)
    loss = GumbelTD3Loss(actor, critic, **kwargs)
    loss.make_value_estimator(gamma=GAMMA)
    with torch.no_grad():
        for params in (loss.actor_network_params, loss.target_actor_network_params):
            params["module", "0", "module", "net", "2", "weight"].zero_()
            bias = params["module", "0", "module", "net", "2", "bias"]
            bias.zero_()
            bias[CHOSEN] = PEAK
        # targets differ from the online critics, as they do after a few soft updates
        for p in loss.target_qvalue_network_params.values(True, True):
            p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    return loss


def _q(params: TensorDict, i: int, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Critic ``i`` by hand: ``W2 relu(W0 [o, a] + b0) + b2``, one value per sample."""
    w0, b0 = params["module", "net", "0", "weight"][i], params["module", "net", "0", "bias"][i]
    w2, b2 = params["module", "net", "2", "weight"][i], params["module", "net", "2", "bias"][i]
    x = torch.cat([obs, action], -1)
    return (torch.relu(x @ w0.T + b0) @ w2.T + b2).detach().flatten()


def _transitions(batch: int = 12, seed: int = 1) -> TensorDict:
    """Mixed flags: terminal, truncated (done but not terminated: still bootstrapped) and running."""
    g = torch.Generator().manual_seed(seed)
    terminated = torch.tensor([True, False, False, True, False, False] * (batch // 6))[:, None]
    truncated = torch.tensor([False, True, False, False, False, True] * (batch // 6))[:, None]
    return TensorDict({
        ("agent", "observation"): torch.randn(batch, 1, OBS, generator=g),
        ("agent", "action"): torch.eye(HEAD)[torch.randint(HEAD, (batch, 1), generator=g)],
        ("next", "agent", "observation"): torch.randn(batch, 1, OBS, generator=g),
        ("next", "agent", "reward"): 3 * torch.randn(batch, 1, 1, generator=g) + 1,
        ("next", "done"): terminated | truncated,
        ("next", "terminated"): terminated,
    }, [batch])


def _hand_target(loss: GumbelTD3Loss, data: TensorDict, reward: torch.Tensor) -> torch.Tensor:
    """``r + gamma (1 - terminated) min(Q1', Q2')(o', e_CHOSEN)`` per sample (eq. 4.6)."""
    next_obs = data["next", "agent", "observation"].squeeze(1)
    chosen = torch.eye(HEAD)[[CHOSEN] * len(next_obs)]
    params = loss.target_qvalue_network_params
    q_next = torch.minimum(_q(params, 0, next_obs, chosen), _q(params, 1, next_obs, chosen))
    not_terminated = (~data["next", "terminated"]).float().flatten()
    return reward + GAMMA * not_terminated * q_next


def test_td3_target_per_sample_with_mixed_terminal_flags() -> None:
    loss = _peaked_loss(normalize_rewards=False)
    data = _transitions()
    _, info = loss.value_loss(data)
    expected = _hand_target(loss, data, data["next", "agent", "reward"].flatten())
    q_next_only = expected - data["next", "agent", "reward"].flatten()
    assert (q_next_only[data["next", "terminated"].flatten()] == 0).all()
    assert (q_next_only[~data["next", "terminated"].flatten()].abs() > 1e-4).all()  # truncated ones bootstrap
    assert info["target_value"].shape == (12, 1)  # per sample and agent
    assert torch.allclose(info["target_value"].flatten(), expected, atol=1e-5)
    assert loss(data)["target_value"].item() == pytest.approx(expected.mean().item(), abs=1e-5)  # logged as the mean


def test_td3_critic_loss_and_td_error_by_hand() -> None:
    """eq. 4.7 summed over the twins: ``sum_i mean_B (Q_i(o, a) - y)^2``; the TD error (for
    prioritised replay) is the larger of the twins' squared errors, per sample."""
    loss = _peaked_loss(normalize_rewards=False)
    data = _transitions()
    out = loss(data)
    y = _hand_target(loss, data, data["next", "agent", "reward"].flatten())
    obs, action = data["agent", "observation"].squeeze(1), data["agent", "action"].squeeze(1)
    errors = torch.stack([(_q(loss.qvalue_network_params, i, obs, action) - y).pow(2) for i in range(2)])
    assert out["loss_qvalue"].item() == pytest.approx(errors.mean(-1).sum().item(), rel=1e-5)
    assert torch.allclose(out["td_error"], errors.max(0).values, rtol=1e-5, atol=1e-6)
    assert out["pred_value"].item() == pytest.approx(torch.stack(
        [_q(loss.qvalue_network_params, i, obs, action) for i in range(2)]).mean().item(), rel=1e-5, abs=1e-6)


def test_reward_normalisation_by_hand() -> None:
    """eq. 5.1 inside the target: ``(r - mean(r)) / (std(r) + 1e-5)`` over the batch (unbiased std)."""
    loss = _peaked_loss(normalize_rewards=True)
    data = _transitions()
    r = data["next", "agent", "reward"].flatten().double()
    normalised = (r - r.sum() / len(r)) / (((r - r.mean()).pow(2).sum() / (len(r) - 1)).sqrt() + 1e-5)
    assert REWARD_NORM_EPS == 1e-5
    _, info = loss.value_loss(data)
    assert torch.allclose(info["target_value"].flatten(), _hand_target(loss, data, normalised.float()), atol=1e-5)
    assert torch.equal(data["next", "agent", "reward"].flatten(), r.float())  # the batch itself is untouched


def test_actor_loss_and_logit_regulariser_by_hand() -> None:
    """eq. 5.2: ``-mean Q1(o, mu(o)) + reg * mean(l^2)``, the *first* critic, not the min. With the
    peaked actor, ``mu(o) = e_CHOSEN`` and the logits are ``PEAK`` on one of five heads."""
    reg = 0.01
    loss = _peaked_loss(logit_regularization=reg)
    data = _transitions()
    out = loss(data)
    obs = data["agent", "observation"].squeeze(1)
    chosen = torch.eye(HEAD)[[CHOSEN] * len(obs)]
    q1 = _q(loss.qvalue_network_params, 0, obs, chosen)
    q2 = _q(loss.qvalue_network_params, 1, obs, chosen)
    assert (q1 - q2).abs().mean() > 1e-2  # the twins differ, so Q1 is pinned
    logit_term = reg * PEAK ** 2 / HEAD
    assert out["logit_penalty"].item() == pytest.approx(logit_term, rel=1e-5)
    assert out["loss_actor"].item() == pytest.approx(-q1.mean().item() + logit_term, rel=1e-5)
    assert out["state_action_value_actor"].item() == pytest.approx(q1.mean().item(), rel=1e-5, abs=1e-6)

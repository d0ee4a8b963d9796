"""The opponent-model LossModules recomputed by hand from their networks' outputs.

Each test runs the loss on random ``[B, T]`` (or ``[B, 3, T]``) episodes with a reset inside the
window, replaces the decoders by recorders where it matters, and rebuilds the number from the
encoder's outputs with ``torch.distributions``, ``F.cross_entropy`` and eq. 4.4 written out: what
goes where (which step the decoders see, which role is the anchor, which KL direction) is pinned.
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn
from torch.distributions import Normal, kl_divergence
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from vom_torchrl.modules.opponent_model import (
    make_opponent_encoder,
    make_recurrent_encoder,
)
from vom_torchrl.objectives.grover import GroverLoss
from vom_torchrl.objectives.inference_kl import InferenceKLLoss
from vom_torchrl.objectives.triplet import TripletLoss
from vom_torchrl.objectives.vae import VAELoss
from vom_torchrl.tasks import TASKS

SPEC = TASKS["speaker_listener"]
B, T, Z, WIDTH = 4, 6, 3, 8
OBS, ACT = SPEC.opponent_obs_dim, SPEC.opponent_action_dim


def _episodes(batch: tuple[int, ...] = (B,), seed: int = 0) -> TensorDict:
    """Random opponent data; every sequence starts an episode at t = 0 and the first starts another at t = 4."""
    g = torch.Generator().manual_seed(seed)
    is_init = torch.zeros(*batch, T, 1, dtype=torch.bool)
    is_init[..., 0, :] = True
    is_init.view(-1, T, 1)[0, 4] = True
    action = torch.eye(ACT)[torch.randint(ACT, (*batch, T, 1), generator=g)]
    return TensorDict({
        ("opponent", "observation"): torch.randn(*batch, T, 1, OBS, generator=g),
        ("opponent", "action"): action,
        "is_init": is_init,
    }, [*batch, T])


class Recorder(nn.Module):
    """A decoder that records its inputs and answers with fixed random outputs."""

    def __init__(self, out: torch.Tensor) -> None:
        super().__init__()
        self.out, self.inputs = out, []

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        self.inputs.append(inputs)
        return self.out + 0 * inputs[0].sum(-1, keepdim=True)  # keeps the graph connected to z


def _run_encoder(encoder, data: TensorDict) -> TensorDict:
    """The encoder over whole episodes from a zero state, deterministically (loc, not a sample)."""
    with torch.no_grad(), set_recurrent_mode(True), set_exploration_type(ExplorationType.DETERMINISTIC):
        return encoder(data.copy())


def test_vae_loss_by_hand() -> None:
    """eq. 4.2-4.3: ``o_t`` decoded from ``(z_t, o_{t-1}, a_{t-1})`` (zero at every episode start),
    ``a_t`` from ``(z_t, o_t)``; squared error summed over features, cross-entropy, both averaged
    over steps; KL(q || N(0, I)) summed over z, averaged, weighted by beta."""
    torch.manual_seed(0)
    encoder = make_opponent_encoder(SPEC, Z, WIDTH)
    g = torch.Generator().manual_seed(1)
    obs_out, act_out = torch.randn(B, T, OBS, generator=g), torch.randn(B, T, ACT, generator=g)
    obs_decoder, action_decoder = Recorder(obs_out), Recorder(act_out)
    loss = VAELoss(encoder, obs_decoder, action_decoder, SPEC.opponent_action_heads, beta=0.37)
    data = _episodes()
    torch.manual_seed(2)
    out = loss(data)

    obs, action = data["opponent", "observation"][..., 0, :], data["opponent", "action"][..., 0, :]
    (z, prev_obs, prev_action), = obs_decoder.inputs
    (z_a, obs_a), = action_decoder.inputs
    assert torch.equal(z, z_a) and torch.equal(obs_a, obs)
    for b in range(B):
        for t in range(T):
            start = bool(data["is_init"][b, t])
            assert torch.equal(prev_obs[b, t], torch.zeros(OBS) if start else obs[b, t - 1]), (b, t)
            assert torch.equal(prev_action[b, t], torch.zeros(ACT) if start else action[b, t - 1]), (b, t)
    expected_obs = ((obs_out - obs) ** 2).sum(-1).mean()
    expected_action = F.cross_entropy(act_out.reshape(-1, ACT), action.reshape(-1, ACT).argmax(-1))
    assert out["reconstruction_obs"].item() == pytest.approx(expected_obs.item(), rel=1e-5)
    assert out["reconstruction_action"].item() == pytest.approx(expected_action.item(), rel=1e-5)
    assert out["loss_reconstruction"].item() == pytest.approx((expected_obs + expected_action).item(), rel=1e-5)

    ran = _run_encoder(encoder, data)
    loc, scale = ran["embedding", "loc"], ran["embedding", "scale"]
    assert not torch.allclose(z, loc)  # the decoders see a sample, not the mean
    kl = kl_divergence(Normal(loc, scale), Normal(torch.zeros_like(loc), torch.ones_like(scale))).sum(-1).mean()
    assert out["kl"].item() == pytest.approx(kl.item(), rel=1e-5)
    assert out["loss_kl"].item() == pytest.approx(0.37 * kl.item(), rel=1e-5)


def _closed_form_triplet(z: torch.Tensor) -> float:
    """eq. 4.4 per (reference, positive, negative) step of ``z [B, 3, T, d]``, averaged."""
    total, count = 0.0, 0
    for b in range(z.shape[0]):
        for t in range(z.shape[2]):
            anchor, pos, neg = z[b, 0, t].tolist(), z[b, 1, t].tolist(), z[b, 2, t].tolist()
            to_neg = math.dist(anchor, neg)
            to_pos = math.dist(anchor, pos)
            total += 1 / (1 + math.exp(to_neg - to_pos)) ** 2
            count += 1
    return total / count


def _roles(encoder, triplets: TensorDict) -> torch.Tensor:
    """The point encoder run on each role's episodes separately: ``[B, 3, T, d]``."""
    return torch.stack([_run_encoder(encoder, triplets[:, k])["embedding", "z"] for k in range(3)], 1)


def test_triplet_loss_compares_reference_positive_negative_step_by_step() -> None:
    torch.manual_seed(0)
    encoder = make_opponent_encoder(SPEC, Z, WIDTH, point=True)
    triplets = _episodes((B, 3), seed=3)
    out = TripletLoss(encoder, lam=0.7)(triplets)
    expected = _closed_form_triplet(_roles(encoder, triplets))
    assert out["triplet"].item() == pytest.approx(expected, rel=1e-5)
    assert out["loss_triplet"].item() == pytest.approx(0.7 * expected, rel=1e-5)
    swapped = TripletLoss(encoder)(triplets[:, [0, 2, 1]])["triplet"].item()
    assert abs(swapped - expected) > 1e-3  # positive and negative are not interchangeable


def test_grover_loss_by_hand() -> None:
    """Imitation ``-log pi(a_t | o_t, z_t)`` over all three roles' episodes, plus lambda times eq. 4.4."""
    torch.manual_seed(0)
    encoder = make_opponent_encoder(SPEC, Z, WIDTH, point=True)
    triplets = _episodes((B, 3), seed=4)
    logits = torch.randn(3 * B, T, ACT, generator=torch.Generator().manual_seed(5))
    decoder = Recorder(logits)
    out = GroverLoss(encoder, decoder, SPEC.opponent_action_heads, lam=2.5)(triplets)
    flat = triplets.flatten(0, 1)
    (z, obs), = decoder.inputs
    assert torch.equal(obs, flat["opponent", "observation"].flatten(-2))
    assert torch.allclose(z, _roles(encoder, triplets).flatten(0, 1), atol=1e-6)
    action = flat["opponent", "action"].flatten(-2)
    imitation = F.cross_entropy(logits.reshape(-1, ACT), action.reshape(-1, ACT).argmax(-1))
    assert out["loss_imitation"].item() == pytest.approx(imitation.item(), rel=1e-5)
    expected = _closed_form_triplet(_roles(encoder, triplets))
    assert out["triplet"].item() == pytest.approx(expected, rel=1e-5)
    assert out["loss_triplet"].item() == pytest.approx(2.5 * expected, rel=1e-5)


def test_inference_kl_is_kl_from_inference_to_embedding() -> None:
    """eq. 4.11: ``KL(q(z | o) || p(z | opponent))``, summed over z and averaged over steps; the
    embedding's ``loc``/``scale`` read from the data, the inference network run from a zero state."""
    torch.manual_seed(0)
    inference = make_recurrent_encoder([("agent", "observation")], SPEC.learner_obs_dim, Z, WIDTH, prefix="inference")
    g = torch.Generator().manual_seed(6)
    data = _episodes(seed=6).update({
        ("agent", "observation"): torch.randn(B, T, 1, SPEC.learner_obs_dim, generator=g),
        ("embedding", "loc"): torch.randn(B, T, Z, generator=g),
        ("embedding", "scale"): 0.3 + torch.rand(B, T, Z, generator=g),
        # stale recurrent states from collection must be ignored
        ("inference", "h"): torch.randn(B, T, 1, WIDTH, generator=g),
        ("inference", "c"): torch.randn(B, T, 1, WIDTH, generator=g),
    })
    out = InferenceKLLoss(inference)(data)
    q = _run_encoder(inference, data.exclude(("inference", "h"), ("inference", "c")))
    q_dist = Normal(q["inference", "loc"], q["inference", "scale"])
    p_dist = Normal(data["embedding", "loc"], data["embedding", "scale"])
    forward = kl_divergence(q_dist, p_dist).sum(-1).mean().item()
    reverse = kl_divergence(p_dist, q_dist).sum(-1).mean().item()
    assert abs(forward - reverse) > 1e-2
    assert out["kl"].item() == pytest.approx(forward, rel=1e-5)
    assert out["loss_inference"].item() == pytest.approx(forward, rel=1e-5)


def test_reconstruction_loss_by_hand() -> None:
    """LIAM's terms and the one-step ELBO's, recomputed from the encoder's outputs with plain torch:
    the mean squared error over every opponent entry, the cross-entropy summed over action heads and
    opponents,
    and beta times the per-step KL to N(0, I) summed over z."""
    import torch.nn.functional as F

    from vom_torchrl.modules import ConcatMLP
    from vom_torchrl.modules.opponent_model import make_recurrent_encoder
    from vom_torchrl.objectives import ReconstructionLoss

    torch.manual_seed(0)
    b, t, n_opp, obs, heads = 3, 4, 2, 5, [3, 2]
    data = TensorDict({
        ("agent", "observation"): torch.randn(b, t, 1, 6),
        ("opponent", "observation"): torch.randn(b, t, n_opp, obs),
        ("opponent", "action"): torch.cat([F.one_hot(torch.randint(0, h, (b, t, n_opp)), h) for h in heads],
                                          -1).float(),
        "is_init": torch.zeros(b, t, 1, dtype=torch.bool).index_fill_(1, torch.tensor([0]), True),
    }, [b, t])
    for point, beta in ((True, 0.0), (False, 0.5)):
        encoder = make_recurrent_encoder([("agent", "observation")], 6, z_dim=4, width=8, prefix="local", point=point)
        observation = ConcatMLP(4, n_opp * obs, 2, 8)
        action = ConcatMLP(4 + n_opp * obs, n_opp * sum(heads), 2, 8)
        loss = ReconstructionLoss(encoder, heads, observation, action, action_reads_observation=True,
                                  observation_weight=2.0, action_weight=0.5, beta=beta)
        with set_exploration_type(ExplorationType.DETERMINISTIC):  # z is the mean: no sample to redraw
            out = loss(data)
            embedded = loss.embed(data)
        z = embedded.get(("local", "z"))
        mse = (observation(z) - data["opponent", "observation"].flatten(-2)).pow(2).mean()
        logits = action(z, data["opponent", "observation"].flatten(-2)).reshape(b, t, n_opp, sum(heads))
        target = data["opponent", "action"]
        ce = sum(F.cross_entropy(lg[..., j, :].reshape(-1, h), tg[..., j, :].reshape(-1, h).argmax(-1))
                 for j in range(n_opp) for lg, tg, h in zip(logits.split(heads, -1), target.split(heads, -1), heads))
        kl = torch.tensor(0.0)
        if beta:
            loc, scale = embedded.get(("local", "loc")), embedded.get(("local", "scale"))
            kl = (0.5 * (loc.pow(2) + scale.pow(2) - 1 - 2 * scale.log())).sum(-1).mean()
        assert out["observation_error"] == pytest.approx(mse.item(), rel=1e-5)
        assert out["action_cross_entropy"] == pytest.approx(ce.item(), rel=1e-5)
        assert out["kl_prior"] == pytest.approx(kl.item(), rel=1e-5, abs=1e-7)
        assert out["loss_reconstruction"].item() == pytest.approx((2.0 * mse + 0.5 * ce + beta * kl).item(), rel=1e-5)

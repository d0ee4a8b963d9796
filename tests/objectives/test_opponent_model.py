"""VAE + triplet losses in TorchRL's pattern, and a tiny problem they solve in seconds."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from vom_torchrl.envs import make_env
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.metrics import iicr
from vom_torchrl.modules.opponent_model import ActionDecoder, ObservationDecoder, make_opponent_encoder
from vom_torchrl.objectives.kl import gaussian_kl
from vom_torchrl.objectives.triplet import TripletLoss, inverse_squared_softmax
from vom_torchrl.objectives.vae import VAELoss
from vom_torchrl.tasks import TASKS

SPEC = TASKS["speaker_listener"]


def _episodes(ids: list[int], seed: int = 0) -> TensorDict:
    """Opponent trajectories [N, 25] against a random listener, one episode per id."""
    torch.manual_seed(seed)
    env = make_env("speaker_listener", "vmas", num_envs=len(ids), seed=seed, opponent_id=ids)
    return env.rollout(25, break_when_any_done=False).select("opponent", "is_init", "opponent_id")


def _model(width: int = 32):
    torch.manual_seed(0)
    encoder = make_opponent_encoder(SPEC, z_dim=4, width=width)
    vae = VAELoss(encoder, ObservationDecoder(SPEC, 4, width), ActionDecoder(SPEC, 4, width),
                  SPEC.opponent_action_heads)
    return encoder, vae, TripletLoss(encoder)


def _triplets(data: TensorDict, n: int, generator: torch.Generator) -> TensorDict:
    ids = data["opponent_id"][:, 0, 0]
    a = torch.randint(len(ids), (n,), generator=generator)
    pools = [torch.nonzero(ids == m).flatten() for m in range(2)]
    pick = lambda members: members[torch.randint(len(members), (1,), generator=generator)]  # noqa: E731
    pos = torch.stack([pick(pools[int(ids[i])]) for i in a]).flatten()
    neg = torch.stack([pick(pools[1 - int(ids[i])]) for i in a]).flatten()
    return torch.stack([data[a], data[pos], data[neg]], dim=1)


def test_kl_and_triplet_formulas() -> None:
    assert gaussian_kl(torch.zeros(3, 4), torch.ones(3, 4), torch.zeros(3, 4), torch.ones(3, 4)).abs().max() < 1e-6
    near, far = torch.zeros(1, 2), torch.tensor([[3.0, 4.0]])
    assert inverse_squared_softmax(near, near, far) < 0.01  # positive at the anchor, negative far
    assert inverse_squared_softmax(near, far, near) > 0.98


def test_gradients_reach_only_the_opponent_model() -> None:
    encoder, vae, triplet = _model()
    data = _episodes([0, 1, 0, 1])
    out = vae(data)
    (out["loss_reconstruction"] + out["loss_kl"]).backward()
    assert all(p.grad is not None for p in vae.obs_decoder.parameters())
    assert all(p.grad is not None for p in encoder.parameters())
    before = data.clone()
    triplet(_triplets(data, 4, torch.Generator().manual_seed(0)))
    assert (data == before).all()  # inputs are not mutated


def test_triplet_checks_its_layout() -> None:
    _, _, triplet = _model()
    with pytest.raises(VomError, match=r"\[B, 3, T\]"):
        triplet(_episodes([0, 1]))


@pytest.mark.slow
def test_vae_and_triplet_separate_two_speakers_in_seconds() -> None:
    encoder, vae, triplet = _model()
    train, held_out = _episodes([0, 1] * 32, seed=0), _episodes([0, 1] * 16, seed=1)
    params = list(encoder.parameters()) + list(vae.obs_decoder.parameters()) + list(vae.action_decoder.parameters())
    optimiser = torch.optim.Adam(params, lr=3e-3)
    labels = held_out["opponent_id"][:, 0, 0]
    untrained = iicr(vae.embed(held_out)["embedding", "loc"][:, -1], labels)
    g = torch.Generator().manual_seed(0)
    for _ in range(300):
        batch = _triplets(train, 16, g)
        out, trip = vae(batch[:, 0]), triplet(batch)
        loss = out["loss_reconstruction"] + out["loss_kl"] + trip["loss_triplet"]
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    embedded = vae.embed(held_out)
    last = embedded["embedding", "loc"][:, -1]  # the last step's embedding, as figure 5.2
    # relative to the untrained encoder: "< 1" alone is passed by it (0.83) and by pure noise (0.90);
    # 300 steps reach 0.44 (150 steps only 0.71)
    trained = iicr(last, labels)
    assert trained <= 0.7 * untrained, (untrained, trained)


def test_iicr() -> None:
    tight = torch.tensor([[0.0, 0.0], [0.1, 0.0], [5.0, 5.0], [5.1, 5.0]])
    labels = torch.tensor([0, 0, 1, 1])
    assert iicr(tight, labels) < 0.1
    assert iicr(tight, torch.tensor([0, 1, 0, 1])) > 0.9  # mixed clusters: no separation
    with pytest.raises(VomError, match="at least two agents"):
        iicr(tight, torch.zeros(4, dtype=torch.long))


def test_grover_point_encoder_and_loss() -> None:
    from vom_torchrl.objectives.grover import GroverLoss

    torch.manual_seed(0)
    encoder = make_opponent_encoder(SPEC, z_dim=4, width=16, point=True)
    loss = GroverLoss(encoder, ActionDecoder(SPEC, 4, 16), SPEC.opponent_action_heads)
    data = _episodes([0, 1, 0, 1])
    out = loss(_triplets(data, 4, torch.Generator().manual_seed(0)))
    (out["loss_imitation"] + out["loss_triplet"]).backward()
    assert all(p.grad is not None for p in encoder.parameters())
    assert ("embedding", "scale") not in encoder.out_keys  # a point, not a distribution


def test_inference_kl_trains_only_the_inference_network() -> None:
    from vom_torchrl.modules.opponent_model import make_recurrent_encoder
    from vom_torchrl.objectives.inference_kl import InferenceKLLoss

    encoder, _, _ = _model(width=16)
    inference = make_recurrent_encoder([("agent", "observation")], SPEC.learner_obs_dim, z_dim=4, width=16,
                                       prefix="inference")
    data = _episodes([0, 1]).update(make_env("speaker_listener", "vmas", num_envs=2).rollout(25).select("agent"))
    out = InferenceKLLoss(inference, encoder)(data)
    out["loss_inference"].backward()
    assert all(p.grad is not None for p in inference.parameters())
    assert all(p.grad is None for p in encoder.parameters())


def test_inference_kl_sees_what_the_env_computed_step_by_step() -> None:
    """Training must see execution's embeddings: the loss on a collected episode (whose stored LSTM
    states came from the env) equals the KL of the distributions the env computed at each step."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
    from vom_torchrl.envs.previous_step import PreviousActionReward
    from vom_torchrl.modules.opponent_model import make_recurrent_encoder
    from vom_torchrl.objectives.inference_kl import InferenceKLLoss
    from vom_torchrl.objectives.kl import gaussian_kl

    encoder, _, _ = _model(width=16)
    inference = make_recurrent_encoder([("agent", "observation"), ("agent", "prev_reward")], SPEC.learner_obs_dim + 1,
                                       z_dim=4, width=16, prefix="inference")
    env = make_env("speaker_listener", "vmas", num_envs=3, seed=0)
    for transform in (PreviousActionReward(SPEC.learner_action_dim), OpponentEmbedding(encoder),
                      OpponentEmbedding(inference, prefix="inference")):
        env.append_transform(transform)
    torch.manual_seed(0)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        episodes = env.rollout(25, break_when_any_done=False)
        loss = InferenceKLLoss(inference, encoder)(episodes)["kl"]
    stepwise = gaussian_kl(episodes["inference", "loc"], episodes["inference", "scale"],
                           episodes["embedding", "loc"], episodes["embedding", "scale"]).mean()
    assert loss.item() == pytest.approx(stepwise.item(), rel=1e-4)
    # the embedding stored by the env is the frozen network's: reading it gives the same loss
    stored = InferenceKLLoss(inference)
    assert ("opponent", "action") not in stored.in_keys and ("embedding", "loc") in stored.in_keys
    with torch.no_grad():
        assert stored(episodes)["kl"].item() == pytest.approx(loss.item(), rel=1e-4)
    with pytest.raises(VomError, match="start at episode starts"):
        InferenceKLLoss(inference, encoder)(episodes[:, 1:])

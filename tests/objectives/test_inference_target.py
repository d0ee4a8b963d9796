"""The target inference network psi' (thesis algorithm 2) and the critics' recomputed context."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SoftUpdate

from vom_torchrl.keys import OBSERVATION
from vom_torchrl.modules.opponent_model import make_recurrent_encoder
from vom_torchrl.objectives.inference_kl import InferenceContext, InferenceKLLoss

OBS, Z, B, T = 3, 2, 4, 5


def _loss(delay: bool = True) -> InferenceKLLoss:
    torch.manual_seed(0)
    network = make_recurrent_encoder([OBSERVATION], OBS, z_dim=Z, width=8, prefix="inference", depth=4)
    return InferenceKLLoss(network, delay_inference=delay)


def _episodes() -> TensorDict:
    torch.manual_seed(1)
    obs = torch.randn(B, T + 1, 1, OBS)  # T observations and the last one's next
    init = torch.zeros(B, T, 1, dtype=torch.bool)
    init[:, 0] = True
    return TensorDict({OBSERVATION: obs[:, :-1], "is_init": init, "next": {OBSERVATION: obs[:, 1:]}}, batch_size=[B, T])


def test_target_starts_as_a_copy_and_soft_updates_by_tau() -> None:
    loss = _loss()
    source, target = loss.inference_network_params, loss.target_inference_network_params
    assert all(torch.equal(source.get(k), target.get(k)) for k in source.keys(True, True))
    updater = SoftUpdate(loss, tau=0.1)  # built with the learner: it copies psi into psi' once, here
    before = target.clone()
    with torch.no_grad():
        for p in loss.inference_network.parameters():
            p.add_(1.0)  # as an optimiser step would, in place
    updater.step()
    for k in source.keys(True, True):
        assert torch.allclose(target.get(k), 0.9 * before.get(k) + 0.1 * source.get(k))
        assert not torch.equal(target.get(k), source.get(k))


def test_the_target_is_checkpointed_with_the_loss() -> None:
    loss = _loss()
    SoftUpdate(loss, tau=0.5)
    with torch.no_grad():
        next(iter(loss.target_inference_network_params.values(True, True))).add_(3.0)
    again = _loss()
    again.load_state_dict(loss.state_dict())
    for k, v in loss.target_inference_network_params.items(True, True):
        assert torch.equal(again.target_inference_network_params.get(k), v)


def test_context_is_the_step_by_step_network_now_and_the_target_at_the_next_step() -> None:
    """``z`` at ``t`` is what the current network computes stepping through the episode; ``z'`` at
    ``t`` is what the *target* network computes at ``t + 1``. With the target moved away, the
    next-state context changes and the current one does not."""
    loss = _loss()
    episodes = _episodes()
    network = loss.inference_network

    def stepwise(params) -> torch.Tensor:  # [B, T + 1, Z], one step at a time from a zero state
        obs = torch.cat([episodes[OBSERVATION], episodes["next", OBSERVATION][:, -1:]], 1)
        state, out = None, []
        with params.to_module(network):
            for t in range(T + 1):
                step = TensorDict({OBSERVATION: obs[:, t], "is_init": torch.full((B, 1), t == 0)}, batch_size=[B])
                if state is not None:
                    step.update(state)
                step = network(step)
                out.append(step.get(("inference", "z")))
                state = step["next"].select(("inference", "h"), ("inference", "c"))
        return torch.stack(out, 1)

    with torch.no_grad():
        for p in loss.target_inference_network_params.values(True, True):
            p.add_(0.5 * torch.randn_like(p))
    with set_exploration_type(ExplorationType.DETERMINISTIC):  # z is the mean: comparable numbers
        flat = InferenceContext(loss)(episodes)
        now, target = stepwise(loss.inference_network_params), stepwise(loss.target_inference_network_params)
    assert flat.shape == torch.Size([B * T])
    z, z_next = flat.get(("inference", "z")).view(B, T, Z), flat.get(("next", "inference", "z")).view(B, T, Z)
    torch.testing.assert_close(z, now[:, :-1])
    torch.testing.assert_close(z_next, target[:, 1:])
    assert not torch.allclose(z_next, now[:, 1:])


def test_without_a_target_the_next_context_is_the_current_networks() -> None:
    loss = _loss(delay=False)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        flat = InferenceContext(loss)(_episodes())
    z, z_next = flat.get(("inference", "z")).view(B, T, -1), flat.get(("next", "inference", "z")).view(B, T, -1)
    torch.testing.assert_close(z_next[:, :-1], z[:, 1:])

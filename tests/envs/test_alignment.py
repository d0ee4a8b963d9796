"""Time alignment of what the env transforms write, through a partial reset.

The inference network reads ``a_{t-1}, r_{t-1}`` and the actor reads the embedding of the opponent's
trajectory so far: an off-by-one, or a sub-env that keeps its neighbour's state after a partial
reset, would train on the wrong step without any shape complaining. Episodes here are stepped by
hand, and sub-envs 0 and 2 (not 1) are reset in the middle.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
from torchrl.modules import set_recurrent_mode

from vom_torchrl.envs import make_env
from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
from vom_torchrl.envs.previous_step import PreviousActionReward
from vom_torchrl.modules.opponent_model import make_opponent_encoder
from vom_torchrl.tasks import TASKS

SPEC = TASKS["speaker_listener"]
STEPS, RESET_AT, RESET = 7, 3, torch.tensor([[True], [False], [True]])
Z, WIDTH = 3, 8


@pytest.fixture(scope="module")
def stepped() -> tuple[TensorDict, TensorDict, object]:
    """``STEPS`` transitions ``[3, STEPS]`` with a partial reset before step ``RESET_AT``, the
    tensordicts just before and after that reset, and the encoder the env ran."""
    torch.manual_seed(0)
    encoder = make_opponent_encoder(SPEC, Z, WIDTH)
    env = make_env("speaker_listener", "vmas", 3, seed=0)
    env.append_transform(PreviousActionReward(SPEC.learner_action_dim))
    env.append_transform(OpponentEmbedding(encoder))
    steps, around = [], {}
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        for t in range(STEPS):
            if t == RESET_AT:
                around["before"] = td.clone()
                td["_reset"] = RESET
                td = env.reset(td)
                around["after"] = td.clone()
            td = env.step(env.rand_action(td))
            # after a step_mdp the root also holds the last rewards; they are read under "next"
            steps.append(td.exclude(("agent", "reward"), ("opponent", "reward")).clone())
            td = step_mdp(td)
    env.close()
    return torch.stack(steps, 1), TensorDict(around), encoder


def test_the_reset_is_partial(stepped) -> None:
    episodes, _, _ = stepped
    is_init = episodes["is_init"][..., 0]
    assert is_init[:, 0].all()
    assert is_init[:, RESET_AT].tolist() == RESET.flatten().tolist()
    assert is_init[:, 1:RESET_AT].sum() == 0 and is_init[:, RESET_AT + 1:].sum() == 0


def test_previous_action_and_reward_are_the_last_steps(stepped) -> None:
    """``prev_action[t] == action[t-1]`` and ``prev_reward[t] == reward[t-1]`` inside an episode,
    zeros at every ``is_init``, sub-env by sub-env."""
    episodes, _, _ = stepped
    action, reward = episodes["agent", "action"].float(), episodes["next", "agent", "reward"]
    prev_action, prev_reward = episodes["agent", "prev_action"], episodes["agent", "prev_reward"]
    assert reward.abs().min() > 0  # a zero reward would make "zero at a start" indistinguishable
    for b in range(3):
        for t in range(STEPS):
            if bool(episodes["is_init"][b, t]):
                assert (prev_action[b, t] == 0).all() and (prev_reward[b, t] == 0).all(), (b, t)
            else:
                assert torch.equal(prev_action[b, t], action[b, t - 1]), (b, t)
                assert torch.equal(prev_reward[b, t], reward[b, t - 1]), (b, t)
    # under "next", the step's own action and reward: what the next step will read
    assert torch.equal(episodes["next", "agent", "prev_action"], action)
    assert torch.equal(episodes["next", "agent", "prev_reward"], reward)


def test_partial_reset_restarts_only_the_reset_sub_envs(stepped) -> None:
    """At the partial reset, sub-env 1 keeps its previous action, reward and LSTM state; 0 and 2
    get zeros (prev_*) and an embedding computed from a zero state."""
    _, around, _ = stepped
    before, after = around["before"], around["after"]
    kept = ~RESET.flatten()
    for key in (("agent", "prev_action"), ("agent", "prev_reward"), ("embedding", "h"), ("embedding", "c"),
                ("embedding", "loc")):
        assert torch.equal(after[key][kept], before[key][kept]), key
    assert (after["agent", "prev_action"][~kept] == 0).all() and (after["agent", "prev_reward"][~kept] == 0).all()
    assert not torch.equal(after["embedding", "h"][~kept], before["embedding", "h"][~kept])


def test_embedding_in_the_env_equals_the_encoder_over_each_episode(stepped) -> None:
    """The env's step-by-step embedding at every step equals the encoder run over the whole
    ``[3, T]`` window in sequence mode, which restarts its LSTM from zero at each ``is_init``:
    so the state is reset exactly where an episode starts, and only there."""
    episodes, _, encoder = stepped
    window = episodes.select(("opponent", "observation"), ("opponent", "action"), "is_init")
    with torch.no_grad(), set_recurrent_mode(True), set_exploration_type(ExplorationType.DETERMINISTIC):
        whole = encoder(window.copy())
    assert torch.allclose(episodes["embedding", "loc"], whole["embedding", "loc"], atol=1e-5)
    assert torch.allclose(episodes["embedding", "scale"], whole["embedding", "scale"], atol=1e-5)
    # under "next", the embedding that already includes the step's own opponent data: the
    # following step's embedding wherever that step continues the episode
    episode_continues = ~episodes["is_init"][:, 1:, 0]
    assert torch.allclose(episodes["next", "embedding", "loc"][:, :-1][episode_continues],
                          episodes["embedding", "loc"][:, 1:][episode_continues], atol=1e-6)

"""The learner's view of every task on both backends: specs, keys, opponents, seeding, bad input."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from vom_torchrl.envs import make_env, opponent_sampling
from vom_torchrl.errors import VomError
from vom_torchrl.opponents import OpponentPool
from vom_torchrl.tasks import TASKS, get_task

CONFIGS = [
    ("mpe2", 1, "none"),
    ("mpe2", 3, "vector"),
    ("mpe2", 3, "serial"),
    ("vmas", 1, "serial"),
    ("vmas", 3, "serial"),
]


@pytest.mark.parametrize(("backend", "num_envs", "batching"), CONFIGS)
def test_check_env_specs(task: str, backend: str, num_envs: int, batching: str) -> None:
    env = make_env(task, backend, num_envs=num_envs, batching=batching, seed=1)
    try:
        check_env_specs(env, seed=1)
    finally:
        env.close()


@pytest.mark.slow  # worker processes: seconds to start
def test_check_env_specs_in_worker_processes() -> None:
    """``batching=parallel`` on one task: its workers build the env of the serial path, whose specs
    the test above checks on every task."""
    test_check_env_specs("speaker_listener", "mpe2", 2, "parallel")


@pytest.mark.parametrize("backend", ["mpe2", "vmas"])
def test_learner_view_keys_and_shapes(task: str, backend: str) -> None:
    spec = TASKS[task]
    env = make_env(task, backend, num_envs=2)
    assert list(env.full_action_spec.keys(True, True)) == [("agent", "action")]
    assert env.full_action_spec["agent", "action"].shape == (2, 1, spec.learner_action_dim)
    td = env.rollout(4)
    assert td["agent", "observation"].shape == (2, 4, 1, spec.learner_obs_dim)
    assert td["opponent", "observation"].shape == (2, 4, spec.n_opponents, spec.opponent_obs_dim)
    assert td["opponent", "action"].shape == (2, 4, spec.n_opponents, spec.opponent_action_dim)
    assert td["opponent_id"].shape == (2, 4, 1)
    assert td["next", "agent", "reward"].shape == (2, 4, 1, 1)
    for key in ("done", "terminated", "truncated", "is_init"):
        assert td["next", key].shape == (2, 4, 1), key
    assert td["is_init"][:, 0].all() and not td["is_init"][:, 1:].any()
    # one-hot heads: each head sums to one
    heads = td["agent", "action"].split(list(spec.learner_action_heads), dim=-1)
    assert all((h.sum(-1) == 1).all() for h in heads)


@pytest.mark.parametrize("backend", ["mpe2", "vmas"])
def test_opponent_actions_come_from_the_pool(task: str, backend: str) -> None:
    env = make_env(task, backend, num_envs=3, seed=2)
    pool = opponent_sampling(env).pool
    td = env.rollout(30, break_when_any_done=False)
    expected = pool.act(td["opponent", "observation"], td["opponent_id"].squeeze(-1))
    assert torch.equal(td["opponent", "action"], expected)


@pytest.mark.parametrize("backend", ["mpe2", "vmas"])
def test_episodes_truncate_at_the_task_length(backend: str) -> None:
    env = make_env("spread", backend, num_envs=2)
    td = env.rollout(60, break_when_any_done=False)
    done_steps = td["next", "truncated"][0, :, 0].nonzero().flatten().tolist()
    assert done_steps == [24, 49]
    assert td["is_init"][0, [0, 25, 50], 0].all()


@pytest.mark.parametrize("backend", ["mpe2", "vmas"])
def test_same_seed_same_numbers(backend: str) -> None:
    def run(seed: int) -> torch.Tensor:
        env = make_env("predator_prey", backend, num_envs=2, seed=seed)
        torch.manual_seed(seed)
        td = env.rollout(40, break_when_any_done=False)
        return torch.cat([td["agent", "observation"].flatten(), td["opponent_id"].float().flatten()])

    assert torch.equal(run(3), run(3))
    assert not torch.equal(run(3), run(4))


def test_bad_input_gets_one_line_errors() -> None:
    cases = [
        (dict(task="nope"), "unknown task 'nope'"),
        (dict(task="spread", backend="gym"), "unknown backend 'gym'"),
        (dict(task="spread", num_envs=0), "num_envs must be a positive integer"),
        (dict(task="spread", num_envs=2, batching="none"), "batching='none'"),
        (dict(task="spread", pool=OpponentPool.scripted(get_task("predator_prey"))), "made for task predator_prey"),
        (dict(task="spread", pool="missing"), "no shipped pool 'missing'"),
        (dict(task="spread", pool="/nowhere/pool.json"), "opponent pool file not found"),
        (dict(task="spread", opponent_id=5), "opponent id out of range"),
        (dict(task="spread", opponent_probs=[0.5, 0.5]), "opponent probs must be 5"),
    ]
    for kwargs, message in cases:
        with pytest.raises(VomError, match=message) as info:
            make_env(**kwargs)
        assert "\n" not in str(info.value)


def test_a_wrong_action_shape_is_named() -> None:
    env = make_env("speaker_listener", num_envs=2)
    td = env.reset()
    td["agent", "action"] = torch.zeros(2, 1, 7)
    with pytest.raises(VomError, match="learner action for speaker_listener must end in 5"):
        env.step(td)

"""``BatchedMpe2Env`` (batching="vector") against TorchRL's ``SerialEnv`` of ``PettingZooWrapper``
(batching="serial", the env it replaces): same specs, same numbers, step for step."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from vom_torchrl.envs import make_env
from vom_torchrl.envs.mpe2_batched import BatchedMpe2Env
from vom_torchrl.keys import ACTION

NUM_ENVS = 3
SEED = 5


def both(task: str) -> tuple[TransformedEnv, TransformedEnv]:
    """The learner's env of ``task``, new and old, built alike."""
    return tuple(make_env(task, num_envs=NUM_ENVS, seed=SEED, batching=b) for b in ("vector", "serial"))


def assert_same(new: TensorDictBase, old: TensorDictBase) -> None:
    """Same keys, nested batch sizes, device, dtypes and values, to the bit."""
    assert set(new.keys(True, True)) == set(old.keys(True, True))
    assert new.device == old.device
    for key in new.keys(True):
        a, b = new.get(key), old.get(key)
        if isinstance(a, TensorDictBase):
            assert a.batch_size == b.batch_size, key
        else:
            assert a.dtype == b.dtype, key
            assert torch.equal(a, b), key


def learner_actions(env: TransformedEnv, steps: int, seed: int) -> Iterator[torch.Tensor]:
    """Seeded random one-hot learner actions, the same for both envs whatever they draw themselves."""
    torch.manual_seed(seed)
    actions = [env.full_action_spec[ACTION].rand() for _ in range(steps)]
    return iter(actions)


def rollout(env: TransformedEnv, steps: int, seed: int, tensordict: TensorDictBase | None = None) -> TensorDictBase:
    actions = learner_actions(env, steps, seed)
    return env.rollout(steps, lambda td: td.set(ACTION, next(actions)), break_when_any_done=False,
                       auto_reset=tensordict is None, tensordict=tensordict)


def test_specs_and_layout_are_serial_envs(task: str) -> None:
    new, old = both(task)
    assert isinstance(new.base_env, BatchedMpe2Env)
    assert isinstance(make_env(task, num_envs=2).base_env, BatchedMpe2Env)  # the default
    for env_new, env_old in ((new, old), (new.base_env, old.base_env)):
        assert env_new.input_spec == env_old.input_spec
        assert env_new.output_spec == env_old.output_spec
        assert env_new.batch_size == env_old.batch_size
        assert env_new.device == env_old.device
        assert env_new.reset_keys == env_old.reset_keys
        assert env_new.batch_locked == env_old.batch_locked


@pytest.mark.slow
def test_rollouts_match_step_for_step(task: str) -> None:
    """Two whole episodes and part of a third: every key equal, auto-resets and opponent draws included."""
    new, old = both(task)
    assert_same(rollout(new, 60, seed=1), rollout(old, 60, seed=1))
    # reseeding goes down TorchRL's seed chain alike: the same next seed, the same episodes
    assert new.set_seed(11) == old.set_seed(11)
    assert_same(rollout(new, 30, seed=2), rollout(old, 30, seed=2))
    assert new.set_seed(3, static_seed=True) == old.set_seed(3, static_seed=True) == 3
    assert_same(rollout(new, 30, seed=3), rollout(old, 30, seed=3))


@pytest.mark.slow
@pytest.mark.parametrize("task", ["speaker_listener", "predator_prey"])
def test_partial_resets_match(task: str) -> None:
    """A ``_reset`` mask restarts only its sub-envs; the others' episodes go on, so later
    auto-resets are partial too."""
    envs = both(task)
    resets = []
    for env in envs:
        data = rollout(env, 10, seed=4)
        td = step_mdp(data[:, -1])
        td["_reset"] = torch.tensor([[True], [False], [True]])
        resets.append(env.reset(td))
    assert_same(*resets)
    assert resets[0]["is_init"].flatten().tolist() == [True, False, True]
    later = [rollout(env, 40, seed=5, tensordict=td) for env, td in zip(envs, resets)]
    assert_same(*later)
    truncated = later[0]["next", "truncated"][..., 0]
    assert truncated[0].nonzero().flatten().tolist() == [24]  # restarted by hand after 10 steps
    assert truncated[1].nonzero().flatten().tolist() == [14, 39]  # left alone: its episode went on
    # the base envs' own reset output: sub-envs left alone show their last reset, as in SerialEnv
    mask = torch.tensor([False, True, False])
    assert_same(*(env.base_env._reset(resets[0].empty().set("_reset", mask)) for env in envs))


def test_partial_steps_match() -> None:
    """A ``_step`` mask steps only its sub-envs; the skipped one keeps its entries, as in SerialEnv."""
    outs = []
    for env in both("spread"):
        td = env.reset()
        torch.manual_seed(6)
        td = env.rand_action(td)
        td["_step"] = torch.tensor([True, False, True])
        stepped = env.step(td)
        outs.append((stepped, rollout(env, 5, seed=7, tensordict=step_mdp(stepped))))
    (step_new, after_new), (step_old, after_old) = outs
    assert_same(step_new, step_old)
    assert_same(after_new, after_old)

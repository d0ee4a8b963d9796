"""The VMAS twins agree with the mpe2 scenarios step for step, and work under TorchRL."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch
import vmas
from pettingzoo.utils.env_logger import EnvLogger
from tensordict import TensorDict
from torchrl.envs import VmasEnv
from torchrl.envs.utils import check_env_specs

from vom_torchrl.envs import mpe2_scenarios, vmas_scenarios
from vom_torchrl.errors import VomError
from vom_torchrl.tasks import EPISODE_LENGTH, MOVE_ACTIONS, TASKS, THESIS_SYMBOLS, get_task

#: Largest |mpe2 - VMAS| allowed in any position, observation entry or reward.
#: mpe2 simulates in float64, VMAS in float32 (relative rounding ~1e-7). Free flight keeps the gap
#: there (<2e-6 measured), but contact is stiff (100 N per unit of penetration, i.e. x10 on the
#: velocity error per 0.1 s step) and simple_tag's boundary penalty has slope up to 20, so over 25
#: steps the gap grows: across 200 episodes per task (seeds 0-99, stock and crowded starts) the worst
#: was 1.4e-4 in position, 3.7e-4 in observation (a velocity) and 2.0e-4 in reward, all predator-prey.
#: A real mismatch (integration order, a contact cut-off, action layout) shows as 1e-2 or more.
ATOL = 1e-3
#: Reset seeds of the mpe2 env; each is run from its own start and from a crowded one.
SEEDS = (0, 1, 2, 3, 4)

Action = Callable[[tuple[int, ...], np.random.Generator], np.ndarray]


def _heads(agent: Any, dim_c: int) -> tuple[int, ...]:
    """The one-hot heads of an mpe2 agent's action: move if it moves, a symbol if it speaks."""
    return (MOVE_ACTIONS,) * agent.movable + (dim_c,) * (not agent.silent)


def _one_hot_action(heads: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """A random action as the learner emits it: one one-hot per head, concatenated."""
    return np.concatenate([np.eye(n, dtype=np.float32)[rng.integers(n)] for n in heads])


def _spec_sample(heads: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """A random action from VMAS's spec ([-1, 1] everywhere), which mpe2 clips to [0, 1]."""
    return rng.uniform(-1.0, 1.0, sum(heads)).astype(np.float32)


def _crowd(state: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Everything near the origin, so contact forces act (and are compared) from the first step."""
    return {
        **state,
        "agent_pos": rng.uniform(-0.2, 0.2, state["agent_pos"].shape),
        "landmark_pos": rng.uniform(-0.3, 0.3, state["landmark_pos"].shape),
    }


def _vmas_twin(
    task: str, state: dict[str, np.ndarray], n_symbols: int = THESIS_SYMBOLS
) -> vmas.simulator.environment.Environment:
    env = vmas.make_env(
        scenario=vmas_scenarios.make_scenario(get_task(task), n_symbols),
        num_envs=1,
        continuous_actions=True,
        seed=0,
    )
    vmas_scenarios.set_state(env, state)
    return env


def _assert_agree(what: str, mpe2_value: np.ndarray, vmas_value: torch.Tensor, step: int) -> None:
    np.testing.assert_allclose(
        np.asarray(mpe2_value, dtype=np.float64),
        vmas_value.double().numpy(),
        rtol=0,
        atol=ATOL,
        err_msg=f"{what} at step {step}",
    )


def _run_in_lockstep(
    task: str,
    seed: int,
    crowded: bool = False,
    n_symbols: int = THESIS_SYMBOLS,
    action: Action = _one_hot_action,
) -> None:
    """Start both backends in mpe2's reset state and compare them after every step of an episode."""
    rng = np.random.default_rng(seed)
    mpe2_env = mpe2_scenarios.parallel_env(get_task(task), n_symbols)
    mpe2_env.reset(seed=seed)
    world = mpe2_scenarios.world_of(mpe2_env)
    state = mpe2_scenarios.get_state(world)
    if crowded:
        state = _crowd(state, rng)
        mpe2_scenarios.set_state(world, state)
    vmas_env = _vmas_twin(task, state, n_symbols)
    names = [agent.name for agent in vmas_env.agents]
    assert names == list(mpe2_env.agents) == list(TASKS[task].agents)
    heads = [_heads(agent, world.dim_c) for agent in world.agents]

    obs = {name: mpe2_env.unwrapped.observe(name) for name in names}
    vmas_obs = vmas_env.get_from_scenario(
        get_observations=True, get_rewards=False, get_infos=False, get_dones=False
    )[0]
    for i, name in enumerate(names):
        _assert_agree(f"{name} observation", obs[name], vmas_obs[i][0], 0)

    for step in range(1, EPISODE_LENGTH + 1):
        actions = {name: action(agent_heads, rng) for name, agent_heads in zip(names, heads)}
        obs, rewards, *_ = mpe2_env.step(actions)
        vmas_obs, vmas_rewards, _, _ = vmas_env.step([torch.from_numpy(actions[n])[None] for n in names])
        for i, name in enumerate(names):
            vmas_pos = vmas_env.world.agents[i].state.pos[0]
            _assert_agree(f"{name} position", world.agents[i].state.p_pos, vmas_pos, step)
            _assert_agree(f"{name} observation", obs[name], vmas_obs[i][0], step)
            _assert_agree(f"{name} reward", rewards[name], vmas_rewards[i][0], step)
            assert vmas_obs[i].dtype == torch.float32


@pytest.mark.parametrize("crowded", [False, True], ids=["stock_start", "crowded_start"])
@pytest.mark.parametrize("seed", SEEDS)
def test_vmas_twin_follows_mpe2(task: str, seed: int, crowded: bool) -> None:
    _run_in_lockstep(task, seed, crowded)


@pytest.mark.parametrize("task", ["speaker_listener", "double_speaker_listener"])
def test_twins_agree_with_another_symbol_count(task: str) -> None:
    _run_in_lockstep(task, seed=0, n_symbols=3)


def test_out_of_range_actions_are_clipped_as_mpe2_clips_them(task: str) -> None:
    EnvLogger.suppress_output()  # mpe2 warns about every clipped action
    try:
        _run_in_lockstep(task, seed=0, action=_spec_sample)
    finally:
        EnvLogger.unsuppress_output()


def test_state_round_trips(task: str) -> None:
    mpe2_env = mpe2_scenarios.parallel_env(get_task(task))
    mpe2_env.reset(seed=3)
    state = mpe2_scenarios.get_state(mpe2_scenarios.world_of(mpe2_env))
    back = vmas_scenarios.get_state(_vmas_twin(task, state))
    assert back.keys() == state.keys()
    np.testing.assert_array_equal(back["goal"], state["goal"])
    for key in ("agent_pos", "agent_vel", "landmark_pos"):
        np.testing.assert_allclose(back[key], state[key], atol=1e-7)


def _torchrl_env(task: str, num_envs: int = 4) -> VmasEnv:
    spec = TASKS[task]
    return VmasEnv(
        scenario=vmas_scenarios.make_scenario(get_task(task)),
        num_envs=num_envs,
        continuous_actions=True,
        group_map={"agent": [spec.learner], "opponent": list(spec.opponents)},
        seed=0,
    )


def test_torchrl_specs_check(task: str) -> None:
    check_env_specs(_torchrl_env(task), seed=0)


def test_dims_match_the_task_and_mpe2(task: str) -> None:
    spec = TASKS[task]
    env = _torchrl_env(task)
    obs_spec, action_spec = env.full_observation_spec, env.full_action_spec
    assert obs_spec["agent", "observation"].shape == (4, 1, spec.learner_obs_dim)
    assert obs_spec["opponent", "observation"].shape == (4, spec.n_opponents, spec.opponent_obs_dim)
    assert action_spec["agent", "action"].shape == (4, 1, spec.learner_action_dim)
    assert action_spec["opponent", "action"].shape == (4, spec.n_opponents, spec.opponent_action_dim)
    mpe2_env = mpe2_scenarios.parallel_env(get_task(task))
    for agent in env._env.agents:
        assert env._env.get_agent_action_size(agent) == mpe2_env.action_space(agent.name).shape[0]
        assert env._env.observation_space[env._env.agents.index(agent)].shape == (
            mpe2_env.observation_space(agent.name).shape
        )


def test_partial_reset_touches_only_the_reset_env(task: str) -> None:
    env = _torchrl_env(task)
    env.rollout(3)
    before = [vmas_scenarios.get_state(env._env, i) for i in range(4)]
    env.reset(TensorDict({"_reset": torch.tensor([[False], [True], [False], [False]])}, batch_size=[4]))
    after = [vmas_scenarios.get_state(env._env, i) for i in range(4)]
    for i in (0, 2, 3):
        for key, value in before[i].items():
            np.testing.assert_array_equal(after[i][key], value)
    assert not np.array_equal(after[1]["agent_pos"], before[1]["agent_pos"])
    np.testing.assert_array_equal(after[1]["agent_vel"], 0.0)
    for agent in env._env.world.agents:
        if agent.state.c is not None:
            assert agent.state.c[1].abs().sum() == 0


def test_reset_distribution_is_mpe2s(task: str) -> None:
    env = vmas.make_env(scenario=vmas_scenarios.make_scenario(get_task(task)), num_envs=256, seed=0)
    agent_pos = torch.stack([a.state.pos for a in env.world.agents])
    landmark_pos = torch.stack([lm.state.pos for lm in env.world.landmarks])
    landmark_range = 0.9 if task == "predator_prey" else 1.0
    assert 0.95 < agent_pos.abs().max() <= 1.0
    assert landmark_range - 0.05 < landmark_pos.abs().max() <= landmark_range
    mpe2_env = mpe2_scenarios.parallel_env(get_task(task))
    mpe2_env.reset(seed=0)
    has_goal = mpe2_scenarios.get_state(mpe2_scenarios.world_of(mpe2_env))["goal"] >= 0
    for i, goals in enumerate(env.scenario.goals.T):
        # every sub-environment draws its own goal, uniformly over the three landmarks
        assert set(goals.tolist()) == ({0, 1, 2} if has_goal[i] else {-1})


def test_a_task_without_a_scenario_is_refused_at_its_lookup() -> None:
    with pytest.raises(VomError):
        vmas_scenarios.make_scenario(get_task("tag"))

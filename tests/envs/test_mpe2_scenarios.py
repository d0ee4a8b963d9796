"""Our mpe2 scenarios: PettingZoo's API test, and agreement with the stock scenarios they extend."""

from __future__ import annotations

import numpy as np
import pytest
from mpe2 import simple_speaker_listener_v4, simple_tag_v3
from pettingzoo.test import parallel_api_test

from vom_torchrl.envs.mpe2_scenarios import SpreadScenario, get_state, parallel_env, set_state, world_of
from vom_torchrl.tasks import TASKS, get_task


def test_parallel_api(task: str) -> None:
    parallel_api_test(parallel_env(get_task(task)), num_cycles=30)


def test_dims_match_the_registry(task: str) -> None:
    spec = TASKS[task]
    env = parallel_env(get_task(task))
    obs, _ = env.reset(seed=0)
    assert obs[spec.learner].shape == (spec.learner_obs_dim,)
    assert all(obs[o].shape == (spec.opponent_obs_dim,) for o in spec.opponents)
    assert env.action_space(spec.learner).shape == (spec.learner_action_dim,)
    assert all(env.action_space(o).shape == (spec.opponent_action_dim,) for o in spec.opponents)


def _one_hot(index: int, size: int) -> np.ndarray:
    out = np.zeros(size, dtype=np.float32)
    out[index] = 1.0
    return out


def _compare_with_stock(ours, stock, sizes: dict[str, int], seed: int, steps: int = 50) -> None:
    """Same seed, the same discrete choices (one-hot for ours): identical observations and rewards."""
    rng = np.random.default_rng(seed)
    obs_a, _ = ours.reset(seed=seed)
    obs_b, _ = stock.reset(seed=seed)
    for step in range(steps):
        for agent in stock.agents:
            np.testing.assert_array_equal(obs_a[agent], obs_b[agent], err_msg=f"{agent} at step {step}")
        choice = {agent: int(rng.integers(sizes[agent])) for agent in stock.agents}
        obs_a, rew_a, *_ = ours.step({a: _one_hot(c, sizes[a]) for a, c in choice.items()})
        obs_b, rew_b, *_ = stock.step(choice)
        assert rew_a == rew_b, f"rewards differ at step {step}"
        if not stock.agents:
            obs_a, _ = ours.reset(seed=seed + step)
            obs_b, _ = stock.reset(seed=seed + step)


def test_three_symbol_speaker_listener_is_stock() -> None:
    ours = parallel_env(get_task("speaker_listener"), n_symbols=3)
    stock = simple_speaker_listener_v4.parallel_env(max_cycles=25)
    _compare_with_stock(ours, stock, {"speaker_0": 3, "listener_0": 5}, seed=7)


def test_predator_prey_is_stock_simple_tag() -> None:
    stock = simple_tag_v3.parallel_env(max_cycles=25)
    sizes = {a: 5 for a in stock.possible_agents}
    _compare_with_stock(parallel_env(get_task("predator_prey")), stock, sizes, seed=3)


def test_spread_reward_is_shared_and_counts_collisions() -> None:
    env = parallel_env(get_task("spread"))
    env.reset(seed=0)
    world = world_of(env)
    state = get_state(world)
    state["agent_pos"] = np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 1.0]])  # agents 0 and 1 overlap
    state["landmark_pos"] = np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 1.0]])
    set_state(world, state)
    scenario: SpreadScenario = env.unwrapped.scenario
    rewards = [scenario.reward(agent, world) for agent in world.agents]
    assert rewards == pytest.approx([-1.0, -1.0, -1.0])


def test_state_round_trip(task: str) -> None:
    env = parallel_env(get_task(task))
    env.reset(seed=1)
    state = get_state(world_of(env))
    other = parallel_env(get_task(task))
    other.reset(seed=2)
    set_state(world_of(other), state)
    for key, value in get_state(world_of(other)).items():
        np.testing.assert_array_equal(value, state[key])
    spec = TASKS[task]
    obs_a = env.unwrapped.observe(spec.learner)
    obs_b = other.unwrapped.observe(spec.learner)
    np.testing.assert_array_equal(obs_a, obs_b)

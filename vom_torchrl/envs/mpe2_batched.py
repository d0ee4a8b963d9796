"""mpe2 in TorchRL: one PettingZoo env wrapped, and N of them behind one batched env.

TorchRL's ``SerialEnv`` over ``PettingZooWrapper`` builds a TensorDict per sub-environment per step
and then stacks them; at 16 sub-environments that bookkeeping costs several times the simulator
itself. :class:`BatchedMpe2Env` holds the N raw PettingZoo envs, steps them in a plain loop and
builds one TensorDict per step from stacked numpy arrays. It emits what the ``SerialEnv`` stack
emits, value for value: the same specs (taken from a ``PettingZooWrapper``), keys, groups and
episode flags; the same seeds per sub-environment (TorchRL's seed chain); the same partial resets
and partial steps. ``tests/envs/test_mpe2_batched.py`` checks this step for step.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl._utils import seed_generator
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import _aggregate_end_of_traj

from vom_torchrl.tasks import TaskSpec


def raw_env(task: TaskSpec) -> Any:
    """The PettingZoo parallel env of a task, with the task's episode length."""
    # mpe2 (and pygame) load only when an mpe2 env is built
    from vom_torchrl.envs.mpe2_scenarios import parallel_env

    return parallel_env(task, max_cycles=task.episode_length)


def pettingzoo_env(task: TaskSpec, groups: dict[str, list[str]]) -> PettingZooWrapper:
    """One mpe2 env in TorchRL's ``PettingZooWrapper``: unbatched, and the reference for the specs."""
    with warnings.catch_warnings():
        # TorchRL warns that it was tested with pettingzoo 1.24; mpe2 needs 1.27, which we test here.
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return PettingZooWrapper(raw_env(task), group_map=groups, categorical_actions=False)


class BatchedMpe2Env(EnvBase):
    """``num_envs`` mpe2 envs of ``task`` as one TorchRL env of batch size ``[num_envs]``.

    A drop-in for ``SerialEnv(num_envs, lambda: pettingzoo_env(task, groups))``: same specs, same
    output, same seeding (sub-env ``i`` gets the ``i``-th seed of TorchRL's chain, as there), and
    a partial reset leaves the other sub-envs' simulators alone.

    Args:
        task: the task's spec (:func:`vom_torchrl.tasks.get_task`).
        groups: TorchRL's ``group_map``: group name -> agent names.
        num_envs: sub-environments.
    """

    def __init__(self, task: TaskSpec, groups: dict[str, list[str]], num_envs: int) -> None:
        super().__init__(batch_size=torch.Size([num_envs]))
        reference = pettingzoo_env(task, groups)
        # one wrapper's specs, on cpu and expanded, as TorchRL's batched envs take them
        specs = reference.specs.to("cpu").expand(self.batch_size)
        reference.close()
        for name in ("full_observation_spec", "full_reward_spec", "full_done_spec"):
            setattr(self, name, specs["output_spec", name])
        for name in ("full_action_spec", "full_state_spec"):
            setattr(self, name, specs["input_spec", name])
        if set(self.full_observation_spec.keys(True, True)) != {(g, "observation") for g in groups}:
            # infos, action masks and global state would need copying too; mpe2 has none
            raise NotImplementedError(f"mpe2 env {task.name} has entries beyond the observations: "
                                      f"{list(self.full_observation_spec.keys(True, True))}")
        self.groups = {group: list(agents) for group, agents in groups.items()}
        self.agents = [agent for agents in self.groups.values() for agent in agents]
        self._envs = [raw_env(task) for _ in range(num_envs)]
        for env in self._envs:
            env.reset()  # as PettingZooWrapper does when it is built
        # what ``_reset`` shows for sub-envs it does not reset: their last reset's observations,
        # as SerialEnv's buffers do (TorchRL then puts the current data in their place)
        self._reset_observations = {
            group: np.zeros(self.full_observation_spec[group, "observation"].shape, dtype=np.float32)
            for group in self.groups
        }
        self.is_closed = False

    # ------------------------------------------------------------------------------------ seeding
    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Reset sub-env ``i`` with the ``i``-th seed of TorchRL's chain; return the next seed."""
        for env in self._envs:
            env.reset(seed=seed)
            if seed is not None and not static_seed:
                seed = seed_generator(seed)
        return seed

    def _set_seed(self, seed: int | None) -> None:
        self.set_seed(seed)

    # ------------------------------------------------------------------------------------- reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        for i in self._reset_mask(tensordict).nonzero().flatten().tolist():
            observations, _ = self._envs[i].reset(**kwargs)
            for group, agents in self.groups.items():
                self._reset_observations[group][i] = np.stack([observations[a] for a in agents])
        # every flag False and the groups' batch sizes set; no device, as SerialEnv's output
        out = self.full_done_spec.zero().clear_device_()
        for group, obs in self._reset_observations.items():
            out.set((group, "observation"), torch.from_numpy(obs.copy()))
        return out

    def _reset_mask(self, tensordict: TensorDictBase | None) -> torch.Tensor:
        """Which sub-envs to reset, read from ``_reset`` entries as ``SerialEnv`` reads them."""
        if tensordict is None:
            return torch.ones(self.batch_size, dtype=torch.bool)
        if "_reset" in tensordict:
            mask = tensordict.get("_reset")
        else:
            mask = _aggregate_end_of_traj(tensordict, reset_keys=self.reset_keys)
        if mask.ndim > 1:
            mask = mask.flatten(1).any(-1)
        return mask.expand(self.batch_size)

    # -------------------------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        stepping = tensordict.get("_step", None)
        if stepping is None or stepping.all():
            return self._step_envs(tensordict, range(len(self._envs)))
        # partial step, as SerialEnv does it: skipped sub-envs keep the input's entries, zeros elsewhere
        stepping = stepping.reshape(self.batch_size)
        stepped = self._step_envs(tensordict[stepping], stepping.nonzero().flatten().tolist())
        out = stepped.new_zeros(self.batch_size)
        out.update(tensordict.select(*out.keys(True, True), strict=False).clone())
        out[stepping] = stepped
        return out

    def _step_envs(self, tensordict: TensorDictBase, indices: Sequence[int]) -> TensorDictBase:
        """Step the sub-envs ``indices`` with the actions in ``tensordict`` (one row each)."""
        actions = [
            self.full_action_spec[group, "action"].to_numpy(tensordict.get((group, "action")))
            for group in self.groups
        ]
        observations: dict[str, list[np.ndarray]] = {group: [] for group in self.groups}
        rewards: list[float] = []
        terminated: list[bool] = []
        truncated: list[bool] = []
        for row, i in enumerate(indices):
            step_actions: dict[str, np.ndarray] = {}
            for agents, action in zip(self.groups.values(), actions):
                step_actions.update(zip(agents, action[row]))
            obs, reward, term, trunc, _ = self._envs[i].step(step_actions)
            for group, agents in self.groups.items():
                observations[group].extend(obs[a] for a in agents)
            rewards.extend(reward[a] for a in self.agents)
            terminated.extend(term[a] for a in self.agents)
            truncated.extend(trunc[a] for a in self.agents)
        return self._output(len(indices), observations, rewards, terminated, truncated)

    def _output(
        self,
        n: int,
        observations: dict[str, list[np.ndarray]],
        rewards: list[float],
        terminated: list[bool],
        truncated: list[bool],
    ) -> TensorDictBase:
        """One TensorDict of ``n`` sub-envs' step results, laid out as ``PettingZooWrapper`` lays them."""
        flat = {
            "reward": np.asarray(rewards, dtype=np.float32).reshape(n, -1, 1),
            "terminated": np.asarray(terminated, dtype=bool).reshape(n, -1, 1),
            "truncated": np.asarray(truncated, dtype=bool).reshape(n, -1, 1),
        }
        flat["done"] = flat["terminated"] | flat["truncated"]
        # the root flags: any agent's, as PettingZooWrapper aggregates a parallel env's
        out = {key: torch.from_numpy(value.any(axis=1)) for key, value in flat.items() if key != "reward"}
        start = 0
        for group, agents in self.groups.items():
            stop = start + len(agents)
            entries = {key: torch.from_numpy(np.ascontiguousarray(value[:, start:stop])) for key, value in flat.items()}
            obs = np.stack(observations[group]).reshape(n, len(agents), -1)
            entries["observation"] = torch.from_numpy(obs)
            out[group] = TensorDict(entries, batch_size=(n, len(agents)))
            start = stop
        return TensorDict(out, batch_size=(n,))

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self.is_closed:
            if raise_if_closed:
                raise RuntimeError("trying to close a closed environment")
            return
        for env in self._envs:
            env.close()
        super().close(raise_if_closed=raise_if_closed)

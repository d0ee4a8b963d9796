"""TorchRL's ``VmasEnv`` without its per-step attribute misses."""

from __future__ import annotations

from torchrl.envs.libs.vmas import VmasEnv as TorchRLVmasEnv


class VmasEnv(TorchRLVmasEnv):
    """TorchRL's ``VmasEnv``, which reads the simulator's ``continuous_actions`` and ``n_agents`` at
    every step through ``EnvBase.__getattr__``; that lists ``dir(self)`` on each miss, about 1.5 ms
    a step and 15% of a test-sized run. Found on the class, they skip it."""

    @property
    def continuous_actions(self) -> bool:
        return self._env.continuous_actions

    @property
    def n_agents(self) -> int:
        return self._env.n_agents

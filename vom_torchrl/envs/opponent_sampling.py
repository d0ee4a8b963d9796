"""The transform that turns a multi-agent env into the learner's env against a pool of opponents.

At every reset (partial resets included) it draws an opponent id per sub-environment; after every
reset and step it computes all opponents' next actions from the pool, vectorised over
sub-environments that hold different ids. The opponents' action is therefore part of what the
learner's env *observes* at time t (``("opponent", "action")``, what TOM and Grover consume), and
the base env reads it back as an input on the next step. The learner's action spec shows only the
learner's action, as one-hot heads.
"""

from __future__ import annotations

from typing import cast
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite, MultiOneHot, OneHot, TensorSpec
from torchrl.envs.transforms import Transform

from vom_torchrl.errors import VomError
from vom_torchrl.keys import ACTION, OPPONENT_ACTION, OPPONENT_ID, OPPONENT_OBSERVATION
from vom_torchrl.opponents.pool import OpponentPool


def one_hot_spec(heads: Sequence[int], shape: Sequence[int], device: torch.device | None = None) -> TensorSpec:
    """A float one-hot spec for ``heads`` (one head: ``OneHot``; several: ``MultiOneHot``) on ``device``."""
    full = torch.Size([*shape, sum(heads)])
    if len(heads) == 1:
        return OneHot(heads[0], shape=full, dtype=torch.float32, device=device)
    return MultiOneHot(list(heads), shape=full, dtype=torch.float32, device=device)


class OpponentSampling(Transform):
    """Draw an opponent from ``pool`` per sub-environment and play its actions.

    Args:
        pool: the opponents; its task fixes the keys' shapes.
        opponent_id: play only this member (evaluation against one opponent), or a sequence with
            one member per sub-environment (evaluation against every member side by side).
        probs: draw members with these probabilities instead of uniformly.
        seed: seed of the transform's own generator, so that the opponent schedule is
            reproducible and independent of the policy's randomness.
        switch_prob: at every step, each sub-environment redraws its member with this probability
            (uniformly, or by ``probs``), so that the opponent may change mid-episode; 0 (the
            default) keeps one member per episode and draws nothing.
        observation_key, opponent_action_key, opponent_id_key, action_key: the entries read (the
            opponents' observations, the learner's action) and written (the opponents' action, the
            id), as in TorchRL's transforms; the defaults are those of ``vom_torchrl.keys``.

    Examples:
        >>> from vom_torchrl.envs import make_env
        >>> env = make_env("speaker_listener", num_envs=4, seed=0)
        >>> td = env.reset()
        >>> td["opponent_id"].shape, td["opponent", "action"].shape
        (torch.Size([4, 1]), torch.Size([4, 1, 5]))
    """

    def __init__(
        self,
        pool: OpponentPool,
        opponent_id: int | Sequence[int] | None = None,
        probs: Sequence[float] | None = None,
        seed: int = 0,
        switch_prob: float = 0.0,
        *,
        observation_key: NestedKey = OPPONENT_OBSERVATION,
        opponent_action_key: NestedKey = OPPONENT_ACTION,
        opponent_id_key: NestedKey = OPPONENT_ID,
        action_key: NestedKey = ACTION,
    ) -> None:
        super().__init__(in_keys=[observation_key], out_keys=[opponent_action_key, opponent_id_key],
                         in_keys_inv=[action_key])
        self.observation_key, self.opponent_action_key = observation_key, opponent_action_key
        self.opponent_id_key, self.action_key = opponent_id_key, action_key
        if opponent_id is not None and probs is not None:
            raise VomError("give either a fixed opponent_id or sampling probs, not both")
        self.pool = pool
        # the schedule (fixed ids, probabilities, generator) lives on the CPU; ids move to the env's device
        self.opponent_id = None if opponent_id is None else torch.as_tensor(opponent_id, dtype=torch.long, device="cpu")
        if self.opponent_id is not None:
            pool.check_ids(self.opponent_id)
        self.probs = None if probs is None else _check_probs(probs, len(pool))
        if not 0.0 <= switch_prob <= 1.0:
            raise VomError(f"switch_prob must be in [0, 1], got {switch_prob}")
        self.switch_prob = float(switch_prob)
        self.generator = torch.Generator().manual_seed(seed)

    def seed(self, seed: int) -> None:
        """Restart the opponent schedule from ``seed``."""
        self.generator.manual_seed(seed)

    # ----------------------------------------------------------------------------------- sampling
    def sample_ids(self, batch_shape: torch.Size) -> torch.Tensor:
        """Opponent ids ``[*batch_shape, 1]`` drawn by the configured rule."""
        shape = torch.Size([*batch_shape, 1])
        if self.opponent_id is not None:
            if self.opponent_id.ndim and self.opponent_id.shape != batch_shape:
                raise VomError(
                    f"{self.opponent_id.numel()} fixed opponent ids given for a batch of {list(batch_shape)} sub-envs"
                )
            return self.opponent_id.expand(batch_shape).reshape(shape).clone()
        return self._draw(shape.numel()).view(shape)

    def _draw(self, n: int) -> torch.Tensor:
        """``n`` members drawn uniformly, or by ``probs``, from the schedule's generator."""
        if self.probs is None:
            return torch.randint(len(self.pool), (n,), generator=self.generator, device=self.generator.device)
        return torch.multinomial(self.probs, n, replacement=True, generator=self.generator)

    def _switched(self, ids: torch.Tensor) -> torch.Tensor:
        """``ids`` with each entry redrawn with probability ``switch_prob`` (the member that plays
        from this step on)."""
        flat = ids.detach().to("cpu").reshape(-1)
        switch = torch.rand(flat.shape, generator=self.generator) < self.switch_prob
        redrawn = self._draw(flat.numel())
        return torch.where(switch, redrawn, flat).view(ids.shape)

    def _play(self, tensordict: TensorDictBase, ids: torch.Tensor) -> None:
        obs = tensordict.get(self.observation_key)
        ids = ids.to(obs.device)  # drawn on the CPU by the schedule's generator
        tensordict.set(self.opponent_id_key, ids)
        tensordict.set(self.opponent_action_key, self.pool.act(obs, ids.squeeze(-1)).to(obs.dtype))

    # ------------------------------------------------------------------------------------- hooks
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # Ids are drawn for every sub-env; after this hook TorchRL keeps the previous values
        # (ids and actions) of the sub-envs that were not reset.
        self._play(tensordict_reset, self.sample_ids(tensordict_reset.batch_size))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        ids = tensordict.get(self.opponent_id_key)
        self._play(next_tensordict, self._switched(ids) if self.switch_prob > 0 else ids)
        return next_tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key, None)
        task = self.pool.task
        if action is None:
            raise VomError(f"the learner's action {self.action_key} is missing from the tensordict")
        if action.shape[-1] != task.learner_action_dim:
            raise VomError(
                f"learner action for {task.name} must end in {task.learner_action_dim} "
                f"(one-hot heads {list(task.learner_action_heads)}), got shape {list(action.shape)}"
            )
        return tensordict.set(self.action_key, action.to(torch.float32))

    # -------------------------------------------------------------------------------------- specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        task = self.pool.task
        batch = observation_spec.shape
        device = observation_spec.device  # a spec on another device than its env's is refused
        observation_spec[self.opponent_action_key] = one_hot_spec(
            task.opponent_action_heads, (*batch, task.n_opponents), device
        )
        observation_spec[self.opponent_id_key] = Categorical(len(self.pool), shape=(*batch, 1), dtype=torch.long,
                                                             device=device)
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        task = self.pool.task
        actions = input_spec["full_action_spec"]
        # the base env's opponents' action is played by this transform: it leaves the action spec
        group, *name = cast(tuple[str, ...], self.opponent_action_key)
        opponent = actions[group]
        del opponent[tuple(name)]
        if not opponent.keys():
            del actions[group]
        batch = actions.shape
        actions[self.action_key] = one_hot_spec(task.learner_action_heads, (*batch, 1), actions.device)
        return input_spec


def _check_probs(probs: Sequence[float], size: int) -> torch.Tensor:
    p = torch.as_tensor(probs, dtype=torch.float64, device="cpu")
    if (p.shape != (size,) or (p < 0).any()
            or not torch.isclose(p.sum(), torch.ones((), dtype=torch.float64, device="cpu"))):
        raise VomError(f"opponent probs must be {size} non-negative numbers summing to 1, got {list(probs)}")
    return p.float()

"""A recurrent context recomputed on sampled whole episodes with the current network, for the
critics and the actor update of a variant whose context network is still training."""

from __future__ import annotations

import contextlib
from typing import Any, cast

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from vom_torchrl.errors import VomError
from vom_torchrl.modules.opponent_model import data_in_keys, encode_episodes


class RecomputedContext:
    """``z`` at each step of sampled ``[B, T]`` episodes by ``network`` as it is now, and ``z'`` at
    the next step by the same network under ``target_params`` (a slowly moving copy) when given.

    With ``with_grad`` the gradient of whatever reads ``z`` reaches the network (an encoder trained
    end to end through the policy's losses); ``z'`` never carries one, as TD3's targets do not.
    Takes sequences that start at episode starts and returns their ``B * T`` transitions, ready
    for a transition loss.
    """

    def __init__(self, network: TensorDictModuleBase, target_params: TensorDictParams | None = None,
                 z_key: NestedKey = ("inference", "z"), with_grad: bool = False) -> None:
        self.network = network
        self.target_params = target_params
        self.z_key = z_key
        self.with_grad = with_grad

    @property
    def in_keys(self) -> list[NestedKey]:
        """What a replay must keep for it: the network's inputs, now and at the next step."""
        keys = [k for k in data_in_keys(self.network) if k != "is_init"]
        return [*keys, *[("next", *_tuple(k)) for k in keys], "is_init"]

    def _run(self, sequence: TensorDictBase, target: bool) -> torch.Tensor:
        grad = torch.enable_grad() if self.with_grad and not target else torch.no_grad()
        params: contextlib.AbstractContextManager[Any] = contextlib.nullcontext()
        if target:
            assert self.target_params is not None  # __call__ runs the target only where it has its params
            params = self.target_params.to_module(self.network)
        with grad, params:
            return encode_episodes(self.network, sequence).get(self.z_key)

    @property
    def out_keys(self) -> list[NestedKey]:
        """What it writes: ``z`` and ``z'`` (a replay need not keep them)."""
        return [self.z_key, ("next", *_tuple(self.z_key))]

    def annotate(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch`` (``[B, T]`` episodes) with ``z`` and ``z'`` set, still ``[B, T]``."""
        keys = [k for k in data_in_keys(self.network) if k != "is_init"]
        # T + 1 steps: the T observations the transitions start from, then the last one's next
        sequence = TensorDict({k: torch.cat([batch.get(k), batch.get(("next", *_tuple(k)))[:, -1:]], 1) for k in keys},
                              batch_size=[batch.shape[0], batch.shape[1] + 1])
        init = batch.get("is_init")
        sequence.set("is_init", torch.cat([init, torch.zeros_like(init[:, :1])], 1))
        z = self._run(sequence, target=False)
        z_next = self._run(sequence, target=True) if self.target_params is not None else z.detach()
        out = batch.clone(recurse=False)
        out.set(self.z_key, z[:, :-1])
        out.set(("next", *_tuple(self.z_key)), z_next[:, 1:])
        return out

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        return self.annotate(check_episode_starts(batch, type(self).__name__)).reshape(-1)


class RelabelChain:
    """Several recomputed contexts on one sample of whole episodes, each writing its own ``z``
    (a variant's inference context and the recurrent policy's memories), then flattened once."""

    def __init__(self, *contexts: RecomputedContext) -> None:
        self.contexts = contexts

    @property
    def in_keys(self) -> list[NestedKey]:
        return list(dict.fromkeys(k for c in self.contexts for k in c.in_keys))

    @property
    def out_keys(self) -> list[NestedKey]:
        return [k for c in self.contexts for k in c.out_keys]

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        batch = check_episode_starts(batch, type(self).__name__)
        for context in self.contexts:
            batch = context.annotate(batch)
        return batch.reshape(-1)


def check_episode_starts(batch: TensorDictBase, who: str) -> TensorDictBase:
    """``batch`` if its ``[B, T]`` sequences start at episode starts; refused in one line otherwise."""
    if not bool(batch.get("is_init")[:, 0].all()):
        raise VomError(f"{who} wants [B, T] sequences that start at episode starts (is_init at t=0)")
    return batch


def _tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else cast(tuple[str, ...], tuple(key))

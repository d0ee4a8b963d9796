"""Replay buffers for collector batches: episode sequences for recurrent learners, transitions otherwise.

Both buffers take the ``[num_envs, T]`` batches a TorchRL collector yields. The episode replay
keeps the sub-environments apart (storage ``[capacity // num_envs, num_envs]``: time rows, one
column per sub-environment) so that a sampled sequence is a run of consecutive rows of one column:
it never mixes sub-environments and is always in time order, including across the ring buffer's seam.

Episode boundaries come from ``is_init`` rather than ``("next", "done")``: ``is_init`` is what the
recurrent modules reset on, and it also marks the start of a fresh rollout whose predecessor was
cut without a ``done`` (a new collector, an ``env.rollout`` call), which a done flag would miss.
"""

from __future__ import annotations

from copy import copy
from typing import Protocol

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, SliceSampler, TensorDictReplayBuffer

from vom_torchrl.errors import VomError

EPISODE_KEY = ("replay", "episode")
"""Per-frame episode id the episode replay writes: the replay time step at which the episode began,
or a negative number for one whose start the replay never saw. Only its changes along time matter."""


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise VomError(f"{name} must be a positive integer, got {value!r}")
    return value


def _require_frames(buffer: TensorDictReplayBuffer, frames: int) -> None:
    """Fail before torch does, with the numbers a user can act on."""
    if len(buffer) < frames:
        raise VomError(f"replay holds {len(buffer)} frames, a batch needs {frames}")


def _map_tensors(tree: dict, fn) -> dict:
    """``tree`` with ``fn`` applied to every tensor; a copy of the same type that keeps the
    ``_metadata`` (the stored TensorDict's batch size) a state dict carries."""
    out = copy(tree)
    for key, value in tree.items():
        out[key] = _map_tensors(value, fn) if isinstance(value, dict) else fn(value)
    return out


class FilledRowsCheckpoint(TensorDictReplayBuffer):
    """A replay whose ``state_dict`` holds only the storage rows written so far: a checkpoint taken
    early in a run is the size of its data, not of the capacity (a 1M-frame replay allocated whole
    would be written in full at every checkpoint). Loading pads the rows back to the capacity."""

    #: leading storage rows at full capacity, and frames per row
    capacity_rows: int
    frames_per_row: int = 1

    def state_dict(self) -> dict:
        state = super().state_dict()
        storage = state.get("_storage", {})
        if isinstance(storage.get("_storage"), dict):
            rows = min(self.capacity_rows, -(-storage["_len"] // self.frames_per_row))
            storage["_storage"] = _map_tensors(storage["_storage"], lambda t: t[:rows].clone())
        return state

    def load_state_dict(self, state_dict: dict) -> None:
        storage = dict(state_dict.get("_storage", {}))
        if isinstance(storage.get("_storage"), dict):
            device = self._storage.device  # a checkpoint is read on the CPU; the replay may live on a GPU

            def pad(t: torch.Tensor) -> torch.Tensor:
                t = t.to(device)
                return torch.cat([t, t.new_zeros((self.capacity_rows - t.shape[0], *t.shape[1:]))])

            storage["_storage"] = _map_tensors(storage["_storage"], pad)
            state_dict = {**state_dict, "_storage": storage}
        super().load_state_dict(state_dict)


class EpisodeReplay(FilledRowsCheckpoint):
    """Samples ``[num_sequences, seq_len]`` sequences, each within one episode of one sub-environment.

    Every sequence has exactly ``seq_len`` steps (``strict_length=True``): episode pieces shorter
    than that are never sampled, so there is no padding and no mask. A sequence may start
    mid-episode (burn-in style); ``is_init`` is returned as stored, so ``is_init[:, 0]`` is True
    exactly where the sequence starts an episode and ``is_init[:, 1:]`` is always False. The
    sampler is told not to force ``is_init`` at slice starts (TorchRL's default), since an LSTM that
    resets there would throw away the context a mid-episode start is meant to carry. Slice ends are
    not marked truncated either: the ``[B, T]`` layout already separates sequences.

    Sequences are drawn by picking a stored episode (or the surviving piece of one) uniformly, then
    a start uniformly within it. With ``seq_len`` equal to the episode length only whole episodes
    qualify, so every sequence is one episode from its first step.

    The inherited ``batch_size`` counts frames (``num_sequences * seq_len``), as TorchRL's does.
    """

    def __init__(self, *, capacity: int, num_envs: int, seq_len: int, num_sequences: int,
                 device: str | torch.device = "cpu") -> None:
        capacity = _positive_int("capacity", capacity)
        num_envs = _positive_int("num_envs", num_envs)
        seq_len = _positive_int("seq_len", seq_len)
        num_sequences = _positive_int("batch_size", num_sequences)
        if capacity % num_envs:
            raise VomError(
                f"capacity ({capacity}) must be a multiple of num_envs ({num_envs}): "
                "each sub-environment keeps capacity // num_envs steps"
            )
        if seq_len > capacity // num_envs:
            raise VomError(f"seq_len must be at most capacity // num_envs = {capacity // num_envs}, got {seq_len}")
        if num_sequences * seq_len > capacity:
            raise VomError(
                f"a batch of {num_sequences} sequences of {seq_len} steps needs {num_sequences * seq_len} frames, "
                f"more than the capacity of {capacity}"
            )
        self.num_envs = num_envs
        self.seq_len = seq_len
        self.num_sequences = num_sequences
        self.steps_per_env = capacity // num_envs
        self.capacity_rows, self.frames_per_row = self.steps_per_env, num_envs
        self._open_episode: torch.Tensor | None = None
        super().__init__(
            storage=LazyTensorStorage(capacity, ndim=2, device=device),
            sampler=SliceSampler(
                slice_len=seq_len,
                traj_key=EPISODE_KEY,
                strict_length=True,
                init_key=None,
                truncated_key=None,
                # episode bounds are found by scanning the whole storage; every extend clears the
                # cache, so with many updates per batch this scans once per batch, not per sample
                cache_values=True,
            ),
            batch_size=num_sequences * seq_len,
        )

    def extend(self, data: TensorDictBase, *, update_priority: bool | None = None) -> torch.Tensor:
        """Stores a ``[num_envs, T]`` batch; consecutive calls must continue each other in time.

        The episode id is written here, not read from the collector's trajectory ids, so that data
        from ``env.rollout`` works too and episodes split exactly where ``is_init`` says. An episode
        starting at replay step ``s`` gets id ``s``, which no earlier frame can hold: a fresh episode
        is never merged with the one before it, even if the id carried between calls was lost (a
        restored checkpoint), which at worst splits a continuing episode in two.
        """
        if data.batch_dims != 2 or data.shape[0] != self.num_envs:
            raise VomError(f"episode replay expects batches of shape [{self.num_envs}, T], got {list(data.shape)}")
        steps = data.shape[1]
        if steps > self.steps_per_env:
            # The ring buffer would write some rows twice in one go, and which step wins is undefined.
            raise VomError(
                f"a batch of {steps} steps per sub-environment does not fit a replay of "
                f"{self.steps_per_env} steps per sub-environment"
            )
        is_init = data.get("is_init", default=None)
        if is_init is None:
            raise VomError("episode replay needs an 'is_init' entry (torchrl's InitTracker) to find episode starts")
        first = self.write_count  # counts time steps, one row of all sub-environments each
        step = torch.arange(first, first + steps, device=is_init.device).expand(self.num_envs, steps)
        start = torch.where(is_init.reshape(data.shape), step, -1).cummax(dim=1).values
        carried = (self._open_episode.to(is_init.device) if self._open_episode is not None
                   else torch.full((self.num_envs,), -first - 1, device=is_init.device))
        episode = torch.where(start >= 0, start, carried.unsqueeze(1))
        self._open_episode = episode[:, -1].clone()
        stored = data.clone(recurse=False)
        stored.set(EPISODE_KEY, episode)
        return super().extend(stored, update_priority=update_priority)

    def empty(self, empty_write_count: bool = True) -> None:
        """Forgets the open episodes too: once the step count restarts, their ids could recur."""
        super().empty(empty_write_count)
        self._open_episode = None

    def sample(self) -> TensorDictBase:
        """A ``[num_sequences, seq_len]`` batch, or a :class:`VomError` if the replay cannot fill one yet."""
        _require_frames(self, self.num_sequences * self.seq_len)
        try:
            flat = super().sample()
        except RuntimeError:
            if self.can_sample():
                raise
            raise VomError(
                f"replay holds {len(self)} frames but no {self.seq_len} consecutive steps of one episode yet"
            ) from None
        return flat.reshape(self.num_sequences, self.seq_len)


class TransitionReplay(FilledRowsCheckpoint):
    """Samples ``[batch_size]`` transitions uniformly, with replacement, for feed-forward learners.

    Batches of any shape are flattened on the way in: a transition carries its own ``("next", ...)``
    entries, so neither the sub-environment nor the time order is needed to learn from it.
    """

    def __init__(self, *, capacity: int, batch_size: int, device: str | torch.device = "cpu") -> None:
        capacity = _positive_int("capacity", capacity)
        batch_size = _positive_int("batch_size", batch_size)
        if batch_size > capacity:
            raise VomError(f"a batch of {batch_size} transitions is more than the capacity of {capacity}")
        self.capacity = self.capacity_rows = capacity
        super().__init__(storage=LazyTensorStorage(capacity, device=device), sampler=RandomSampler(),
                         batch_size=batch_size)

    def extend(self, data: TensorDictBase, *, update_priority: bool | None = None) -> torch.Tensor:
        """Stores every frame of ``data`` (e.g. a ``[num_envs, T]`` collector batch)."""
        if data.numel() > self.capacity:
            # The ring buffer would write some slots twice in one go, and which frame wins is undefined.
            raise VomError(f"a batch of {data.numel()} frames does not fit a replay of {self.capacity} frames")
        return super().extend(data.reshape(-1), update_priority=update_priority)

    def sample(self) -> TensorDictBase:
        """A ``[batch_size]`` batch, or a :class:`VomError` while fewer frames than that are stored."""
        _require_frames(self, self.batch_size)
        return super().sample()


def make_episode_replay(capacity: int, num_envs: int, seq_len: int, batch_size: int,
                        device: str | torch.device = "cpu") -> EpisodeReplay:
    """A replay of ``capacity`` frames that samples ``batch_size`` sequences of ``seq_len`` steps.

    Capacity counts frames over all sub-environments, so each keeps ``capacity // num_envs`` steps
    and the oldest steps are overwritten first. A batch may not need more frames than the replay
    can hold, so that a full replay can always serve one. The storage lives on ``device``, where
    its samples are used.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from vom_torchrl.envs import make_env
        >>> env = make_env("speaker_listener", "vmas", num_envs=4)
        >>> replay = make_episode_replay(capacity=4 * 100, num_envs=4, seq_len=25, batch_size=8)
        >>> for batch in Collector(env, policy=None, frames_per_batch=4 * 30, total_frames=4 * 60):
        ...     _ = replay.extend(batch)
        >>> sample = replay.sample()
        >>> sample.shape
        torch.Size([8, 25])
        >>> bool(sample["is_init"][:, 0].all()), bool(sample["is_init"][:, 1:].any())
        (True, False)
    """
    return EpisodeReplay(capacity=capacity, num_envs=num_envs, seq_len=seq_len, num_sequences=batch_size,
                         device=device)


def make_transition_replay(capacity: int, batch_size: int, device: str | torch.device = "cpu") -> TransitionReplay:
    """A replay of ``capacity`` frames on ``device`` that samples ``batch_size`` transitions uniformly."""
    return TransitionReplay(capacity=capacity, batch_size=batch_size, device=device)


class Replay(Protocol):
    """What a learner (:class:`~vom_torchrl.training.learner.Learner`) needs of its replay: the
    two buffers above have it, and so has :class:`SharedReplay`."""

    def __len__(self) -> int: ...

    def extend(self, data: TensorDictBase, /) -> object: ...

    def sample(self) -> TensorDictBase: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict, /) -> None: ...


class SharedReplay:
    """Samples another learner's replay and stores nothing: that learner stores every batch and
    checkpoints the storage, so an auxiliary trained on the same data costs no second copy."""

    def __init__(self, owner: Replay) -> None:
        self.owner = owner

    def __len__(self) -> int:
        return len(self.owner)

    def extend(self, data: object) -> None:
        """Nothing: the owner stored ``data`` already."""

    def sample(self) -> TensorDictBase:
        return self.owner.sample()

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Nothing: the owner's checkpoint holds the storage."""

"""Opponent trajectory datasets: K episodes per pool member, with the member id and a held-out split.

The opponent model trains on these (thesis 4.2: ``E = {E_1, ..., E_M}``) and the embedding metrics
(IICR, table 5.3) are computed on the held-out part, never on training episodes. A dataset is one
safetensors file (tensors ``[N, T, ...]``) and a JSON manifest beside it, written atomically.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import torch
from safetensors.torch import save_file
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write, atomic_write_text, read_manifest_and_tensors, require_keys
from vom_torchrl.keys import IS_INIT, OPPONENT_ACTION, OPPONENT_ID, OPPONENT_OBSERVATION
from vom_torchrl.tasks import TaskSpec

KEYS = (OPPONENT_OBSERVATION, OPPONENT_ACTION, IS_INIT, OPPONENT_ID)
FORMAT = "vom-torchrl/opponent-dataset"


@dataclass
class OpponentDataset:
    """Episodes ``[N, T]`` of the opponents' observations and actions, labelled by member id."""

    task: TaskSpec  # its name is what the manifest keeps
    pool: str
    pool_size: int
    learner: str
    episodes: TensorDict
    held_out: torch.Tensor  # [N] bool
    # the settings it was collected with, as its maker names them (kept in the manifest, so that a
    # caller reusing the file can refuse one made otherwise)
    made_with: dict[str, Any] = field(default_factory=dict)

    def split(self) -> tuple[TensorDict, TensorDict]:
        """(training episodes, held-out episodes)."""
        return self.episodes[~self.held_out], self.episodes[self.held_out]

    def triplets(self, rounds: int, generator: torch.Generator) -> TensorDict:
        """Algorithm 1's batches from the training episodes, ``[rounds * M * (M - 1), 3, T]``.

        For every member ``i``: a reference and a positive episode of ``i`` and, for every other
        member ``j``, a negative episode of ``j``.
        """
        train, _ = self.split()
        ids = train["opponent_id"][:, 0, 0]
        by_member = [torch.nonzero(ids == m).flatten() for m in range(self.pool_size)]
        if any(len(rows) < 2 for rows in by_member):
            raise VomError("every pool member needs at least two training episodes to form triplets")

        def draw(m: int) -> int:
            rows = by_member[m]
            return int(rows[torch.randint(len(rows), (1,), generator=generator)])

        index = [
            (draw(i), draw(i), draw(j))
            for _ in range(rounds) for i in range(self.pool_size) for j in range(self.pool_size) if j != i
        ]
        return train[torch.tensor(index)]

    # ----------------------------------------------------------------------------------- storage
    def save(self, path: str | Path) -> Path:
        path = Path(path).with_suffix(".safetensors")
        tensors = {".".join(cast(tuple[str, ...], k)) if isinstance(k, tuple) else k: self.episodes.get(k).contiguous()
                   for k in KEYS}
        tensors["held_out"] = self.held_out
        atomic_write(path, lambda p: save_file(tensors, str(p)))
        manifest = {"format": FORMAT, "task": self.task.name, "pool": self.pool, "pool_size": self.pool_size,
                    "learner": self.learner, "episodes": int(self.episodes.shape[0]),
                    "held_out": int(self.held_out.sum()), "made_with": self.made_with}
        atomic_write_text(path.with_suffix(".json"), json.dumps(manifest, indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path, task: TaskSpec, pool: str | None = None) -> OpponentDataset:
        """The dataset at ``path``; one collected on another task, or against another pool when
        ``pool`` is given, is refused."""
        path = Path(path).with_suffix(".safetensors")
        manifest_path = path.with_suffix(".json")
        manifest, tensors = read_manifest_and_tensors(manifest_path, path, "opponent dataset")
        if manifest.get("format") != FORMAT:
            raise VomError(f"{manifest_path} is not an opponent dataset manifest")
        require_keys(manifest, ("task", "pool", "pool_size", "learner"), "opponent dataset", manifest_path)
        if manifest["task"] != task.name:
            raise VomError(f"opponent dataset {path} was collected on {manifest['task']}, not {task.name}")
        if pool is not None and pool != manifest["pool"]:
            raise VomError(f"opponent dataset {path} was collected against pool {manifest['pool']!r}, not {pool!r}")
        try:
            held_out = tensors.pop("held_out")
            data = {tuple(k.split(".")) if "." in k else k: v for k, v in tensors.items()}
            episodes = TensorDict(data, batch_size=held_out.shape[:1] + data["is_init"].shape[1:2])
        except (KeyError, RuntimeError) as err:
            raise VomError(f"opponent dataset {path} does not hold [N, T] episodes: {err}") from None
        return cls(task, manifest["pool"], manifest["pool_size"], manifest["learner"], episodes, held_out,
                   manifest.get("made_with", {}))


#: the fewest training episodes per member the embedding networks learn from (the triplet loss
#: draws an anchor and a positive of one member)
MIN_TRAINING_EPISODES = 2


def held_out_per_member(episodes_per_member: int, held_out_fraction: float) -> int:
    """How many of each member's episodes the dataset holds out: at least one, for the IICR."""
    return max(1, round(held_out_fraction * episodes_per_member))


def check_dataset_split(episodes_per_member: int, held_out_fraction: float) -> None:
    """Refuse a dataset too small to leave the embedding networks :data:`MIN_TRAINING_EPISODES`
    training episodes per member once its held-out ones are set aside."""
    held = held_out_per_member(episodes_per_member, held_out_fraction)
    if episodes_per_member - held < MIN_TRAINING_EPISODES:
        raise VomError(f"dataset_episodes={episodes_per_member} leaves {episodes_per_member - held} training "
                       f"episode(s) per member after {held} held out; the embedding networks need at least "
                       f"{MIN_TRAINING_EPISODES}: raise dataset_episodes to {MIN_TRAINING_EPISODES + held} or more")


def collect_opponent_dataset(
    env_factory: Any,
    task: TaskSpec,
    pool_name: str,
    pool_size: int,
    episodes_per_member: int,
    learner: TensorDictModuleBase | None,
    learner_name: str,
    held_out_fraction: float = 0.2,
    seed: int = 0,
) -> OpponentDataset:
    """Play ``episodes_per_member`` greedy episodes against each member with ``learner``.

    ``env_factory(num_envs, opponent_id, seed)`` builds the learner's env (``make_env`` with the
    task and pool bound); ``learner=None`` plays uniformly at random.
    """
    ids = [m for m in range(pool_size) for _ in range(episodes_per_member)]
    env = env_factory(len(ids), ids, seed)
    torch.manual_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(task.episode_length, learner, break_when_any_done=False)
    env.close(raise_if_closed=False)
    # rebuilt leaf by leaf, so that nested entries carry the episode batch only, as after a load
    episodes = TensorDict({k: rollout.get(k).clone() for k in KEYS}, batch_size=rollout.shape)
    held_out = torch.zeros(len(ids), dtype=torch.bool)
    per_member = held_out_per_member(episodes_per_member, held_out_fraction)
    for m in range(pool_size):  # the last episodes of every member are held out
        start = (m + 1) * episodes_per_member - per_member
        held_out[start : (m + 1) * episodes_per_member] = True
    return OpponentDataset(task, pool_name, pool_size, learner_name, episodes, held_out)

"""An :class:`OpponentPool`: M fixed policies for one task, acting for all opponents at once.

On disk a pool is two files side by side: ``NAME.safetensors`` (the members' parameters, each
tensor with a leading member dimension) and ``NAME.json`` (the manifest: task, opponent agents,
dims, the policy kind, how each member was made and by which command). Loading reads tensors with
safetensors and JSON with :mod:`json`, so a pool file can never execute code.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from vom_torchrl.registry import Registry
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.io import (
    atomic_write,
    atomic_write_text,
    check_plain_name,
    read_manifest_and_tensors,
    require_fields,
)
from vom_torchrl.opponents.learned import LEARNED_KINDS
from vom_torchrl.opponents.scripted import SCRIPTED_KINDS, scripted_families
from vom_torchrl.tasks import TASKS, TaskSpec

FORMAT = "vom-torchrl/opponent-pool"
FORMAT_VERSION = 1
SHIPPED_POOLS = Path(__file__).parent / "pools"
SCRIPTED_COMMAND = "vom make-scripted-pools"
#: Pool names that stand for another pool per task. ``thesis``: the opponents of the thesis's
#: experiment (section 5.3): speakers whose codes overlap for speaker-listener, MADDPG teams (double
#: speaker-listener's speaking those same codes) for the other three tasks.
POOL_ALIASES: dict[str, dict[str, str]] = {
    "thesis": {"speaker_listener": "overlapping", "double_speaker_listener": "maddpg",
               "predator_prey": "maddpg", "spread": "maddpg"},
}
#: every policy kind a manifest may name: functions of this package, never code from the file
POLICY_KINDS = Registry.of("opponent policy kind", {**SCRIPTED_KINDS, **LEARNED_KINDS})


class OpponentPool:
    """Fixed opponent policies for one task; member ``i`` is chosen per sub-environment by id.

    Args:
        task: the task the members play.
        kind: the policy kind, a key of :data:`POLICY_KINDS`.
        params: tensors with a leading dimension of size M, one slice per member.
        members: one manifest entry per member (at least a ``description``).
        command: the command that regenerates this pool.
        name: the pool's name, also its file name (``NAME.json``).
        report: how the pool was judged (acceptance table, member agreement), kept in the manifest.

    Examples:
        >>> pool = OpponentPool.shipped(get_task("speaker_listener"))
        >>> obs = torch.eye(3)[None, :1].expand(4, 1, 3)      # goal colour red, 4 sub-envs
        >>> pool.act(obs, torch.tensor([0, 1, 2, 3])).argmax(-1).squeeze(-1)
        tensor([0, 1, 2, 3])
    """

    def __init__(
        self,
        task: TaskSpec,
        kind: str,
        params: Mapping[str, torch.Tensor],
        members: list[dict[str, Any]],
        command: str,
        name: str = "pool",
        report: dict[str, Any] | None = None,
    ) -> None:
        self.task = task
        if kind not in POLICY_KINDS:
            raise VomError(f"unknown opponent policy kind {kind!r}; known kinds: {', '.join(POLICY_KINDS)}")
        if not members:
            raise VomError(f"pool {name!r} has no members")
        sizes = {k: v.shape[0] for k, v in params.items()}
        if set(sizes.values()) != {len(members)}:
            raise VomError(f"pool {name!r}: parameter member counts {sizes} do not match {len(members)} members")
        self.kind = kind
        self.params = {k: v.contiguous() for k, v in params.items()}
        self.members = members
        self.command = command
        self.name = name
        self.report = report or {}
        self._act = POLICY_KINDS[kind]
        self._check_members_act()

    def _check_members_act(self) -> None:
        """Every member acts on a few observations (zeros and each unit vector) with finite
        actions of the task's shape: parameters of the wrong shape, dtype or values are refused
        here in one line, not at the first environment step from inside torch."""
        task, members = self.task, len(self)
        device = self.device
        probes = torch.cat([torch.zeros(1, task.opponent_obs_dim, device=device),
                            torch.eye(task.opponent_obs_dim, device=device)])
        obs = probes[:, None].expand(-1, task.n_opponents, -1).repeat(members, 1, 1)
        ids = torch.arange(members, device=device).repeat_interleave(len(probes))
        wanted = (len(ids), task.n_opponents, sum(task.opponent_action_heads))
        try:
            actions = self._act(obs, {k: v[ids] for k, v in self.params.items()})
        except (RuntimeError, IndexError, KeyError, ValueError, TypeError) as err:
            raise VomError(f"pool {self.name!r}: the members' parameters do not fit policy kind {self.kind!r}: "
                           f"{first_line(err)}") from None
        if tuple(actions.shape) != wanted or not actions.is_floating_point() or not torch.isfinite(actions).all():
            raise VomError(f"pool {self.name!r}: the members' parameters do not fit policy kind {self.kind!r}: "
                           f"actions of shape {list(actions.shape)} ({actions.dtype}), expected finite {list(wanted)}")

    def __len__(self) -> int:
        return len(self.members)

    def __repr__(self) -> str:
        return f"OpponentPool(task={self.task.name!r}, name={self.name!r}, kind={self.kind!r}, size={len(self)})"

    # ------------------------------------------------------------------------------------ acting
    def act(self, obs: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
        """Actions ``[*B, n_opp, act]`` (concatenated one-hot heads) of member ``ids[b]`` in sub-env b."""
        task = self.task
        expected = (task.n_opponents, task.opponent_obs_dim)
        if tuple(obs.shape[-2:]) != expected:
            raise VomError(
                f"pool for {task.name} expects opponent observations [..., {expected[0]}, {expected[1]}], "
                f"got {list(obs.shape)}"
            )
        if ids.shape != obs.shape[:-2]:
            raise VomError(f"opponent ids of shape {list(ids.shape)} do not match the batch {list(obs.shape[:-2])}")
        self.check_ids(ids)
        gathered = {k: v[ids] for k, v in self.params.items()}
        return self._act(obs, gathered)

    @property
    def device(self) -> torch.device:
        """Where the members' parameters live, and so where they act."""
        return next(iter(self.params.values())).device

    def to(self, device: str | torch.device) -> OpponentPool:
        """This pool acting on ``device`` (itself when it is there already): the same members,
        name and manifest, so its digest is unchanged."""
        moved = {k: v.to(device) for k, v in self.params.items()}
        if all(moved[k] is v for k, v in self.params.items()):  # ``cuda`` names the ``cuda:0`` they are on
            return self
        return OpponentPool(self.task, self.kind, moved, self.members, self.command, self.name, self.report)

    def check_ids(self, ids: torch.Tensor) -> None:
        if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= len(self)):
            raise VomError(
                f"opponent id out of range: got ids in [{int(ids.min())}, {int(ids.max())}], "
                f"pool {self.name!r} has {len(self)} members (0..{len(self) - 1})"
            )

    def subset(self, ids: list[int]) -> OpponentPool:
        """The members ``ids`` as a pool of their own, renumbered ``0..k-1`` and named ``NAME:ids``.

        A smaller pool is a smaller problem (fewer codes to tell apart); the name keeps datasets
        and opponent models of the subset apart from those of the whole pool.
        """
        bad = [i for i in ids if not 0 <= i < len(self)]
        if bad or len(set(ids)) != len(ids) or len(ids) < 1:
            raise VomError(f"pool {self.name!r} has members 0..{len(self) - 1}; cannot take the subset {ids}")
        index = torch.tensor(ids)
        members = [{**self.members[i], "id": new, "source_id": i} for new, i in enumerate(ids)]
        return OpponentPool(self.task, self.kind, {k: v[index] for k, v in self.params.items()}, members,
                            self.command, name=f"{self.name}:{','.join(map(str, ids))}")

    def digest(self) -> str:
        """What the members do (their kind and parameters), not what the files are called: a pool
        changed at the same path gets another digest, a renamed copy the same one."""
        sha = hashlib.sha256(self.kind.encode())
        for key in sorted(self.params):
            tensor = self.params[key]
            sha.update(f"{key}:{tensor.dtype}:{list(tensor.shape)}".encode())
            sha.update(tensor.detach().cpu().contiguous().view(torch.uint8).numpy().tobytes())
        return "sha256:" + sha.hexdigest()[:16]

    # ----------------------------------------------------------------------------------- storage
    def manifest(self) -> dict[str, Any]:
        task = self.task
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "name": self.name,
            "task": task.name,
            "kind": self.kind,
            "opponent_agents": list(task.opponents),
            "opponent_obs_dim": task.opponent_obs_dim,
            "opponent_action_heads": list(task.opponent_action_heads),
            "size": len(self),
            "command": self.command,
            "members": self.members,
            **({"report": self.report} if self.report else {}),
        }

    def save(self, directory: str | Path) -> Path:
        """Write ``NAME.safetensors`` and ``NAME.json`` atomically; returns the manifest path."""
        check_plain_name(self.name, "pool name")  # a name of ../../x would write outside directory
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = directory / f"{self.name}.safetensors"
        manifest = directory / f"{self.name}.json"
        atomic_write(tensors, lambda p: save_file(self.params, str(p)))
        atomic_write_text(manifest, json.dumps(self.manifest(), indent=2) + "\n")
        return manifest

    @classmethod
    def load(cls, path: str | Path, task: TaskSpec) -> OpponentPool:
        """Load a pool of ``task`` from its manifest path (``.json``; the ``.safetensors`` beside
        it); a pool made for another task, or with other dims, is refused.
        """
        manifest_path = Path(path).with_suffix(".json")
        manifest, params = read_manifest_and_tensors(manifest_path, manifest_path.with_suffix(".safetensors"),
                                                     "opponent pool")
        _check_manifest(manifest, manifest_path, task)
        return cls(
            task=task,
            kind=manifest["kind"],
            params=params,
            members=manifest["members"],
            command=manifest["command"],
            name=manifest["name"],
            report=manifest.get("report"),
        )

    @classmethod
    def shipped(cls, task: TaskSpec, name: str = "scripted") -> OpponentPool:
        """A pool that ships with the package (``vom_torchrl/opponents/pools/TASK/NAME``).

        ``name`` may be an alias of :data:`POOL_ALIASES`: ``thesis`` is the pool of the thesis's own
        experiment on every task.
        """
        name = POOL_ALIASES.get(name, {}).get(task.name, name)
        check_plain_name(name, "shipped pool name")  # ../ would load a file from outside the package
        path = SHIPPED_POOLS / task.name / f"{name}.json"
        if not path.is_file():
            available = sorted(p.stem for p in (SHIPPED_POOLS / task.name).glob("*.json"))
            raise VomError(f"no shipped pool {name!r} for task {task.name}; "
                           f"available: {', '.join(available) or 'none'}")
        return cls.load(path, task)

    @classmethod
    def scripted(cls, task: TaskSpec, name: str = "scripted") -> OpponentPool:
        """Build a scripted pool of a task from code (what ``vom make-scripted-pools`` writes)."""
        families = scripted_families(task)
        if name not in families:
            raise VomError(f"no scripted pool {name!r} for task {task.name}; known: {', '.join(families)}")
        family = families[name]
        members = [
            {"id": i, "description": d, "made_by": "scripted", "command": SCRIPTED_COMMAND}
            for i, d in enumerate(family.descriptions)
        ]
        return cls(task, family.kind, family.params, members, SCRIPTED_COMMAND, name=name)


#: every field of a pool manifest and its JSON type
MANIFEST_FIELDS: dict[str, type | tuple[type, int, int]] = {
    "format": str, "version": int, "name": str, "task": str, "kind": str, "opponent_agents": list,
    "opponent_obs_dim": int, "opponent_action_heads": list, "size": int, "command": str, "members": list,
}


def refuse_replacing_another_commands_pool(manifest: Path, task: TaskSpec, command: str) -> None:
    """A pool file of ``task`` at ``manifest`` that ``command`` (e.g. ``vom pretrain-pool``) did not
    make, such as a scripted pool, is not overwritten by it: the shipped pools are each one
    command's output."""
    if not manifest.is_file():
        return
    made_by = " ".join(OpponentPool.load(manifest, task).command.split()[:2])
    if made_by != command:
        raise VomError(f"{manifest} was made by {made_by}, not {command}; "
                       "the new pool would replace it: choose another name")


def _check_manifest(manifest: Any, path: Path, spec: TaskSpec) -> None:
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise VomError(f"{path} is not an opponent pool manifest (format must be {FORMAT!r})")
    require_fields(manifest, MANIFEST_FIELDS, "opponent pool", path)
    if manifest["version"] != FORMAT_VERSION:
        raise VomError(f"opponent pool {path} has format version {manifest['version']!r} (this library reads "
                       f"{FORMAT_VERSION!r})")
    if not isinstance(manifest["members"], list) or not all(isinstance(m, dict) for m in manifest["members"]):
        raise VomError(f"opponent pool {path}: members must be a list of objects, got {manifest['members']!r:.60}")
    if manifest["task"] != spec.name:
        raise VomError(f"opponent pool {path} was made for task {manifest['task']}, not {spec.name}")
    found = (list(manifest["opponent_agents"]), manifest["opponent_obs_dim"], list(manifest["opponent_action_heads"]))
    wanted = (list(spec.opponents), spec.opponent_obs_dim, list(spec.opponent_action_heads))
    if found != wanted:
        raise VomError(
            f"opponent pool {path} does not fit task {spec.name}: "
            f"agents/obs dim/action heads {found}, task has {wanted}"
        )
    if manifest["size"] != len(manifest["members"]):
        raise VomError(f"opponent pool {path}: size {manifest['size']} but {len(manifest['members'])} members")


def write_scripted_pools(directory: str | Path = SHIPPED_POOLS) -> list[Path]:
    """Regenerate every task's scripted pools under ``directory/TASK/`` (``vom make-scripted-pools``)."""
    return [OpponentPool.scripted(spec, name).save(Path(directory) / spec.name)
            for spec in TASKS.values() for name in scripted_families(spec)]

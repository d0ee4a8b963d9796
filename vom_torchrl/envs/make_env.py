"""``make_env``: the learner's TorchRL env for a task, a backend and a pool of opponents."""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Literal, get_args

import torch
from torchrl.envs import Compose, EnvBase, InitTracker, ParallelEnv, SerialEnv, StepCounter, Transform, TransformedEnv

from vom_torchrl.envs.mpe2_batched import BatchedMpe2Env, pettingzoo_env
from vom_torchrl.envs.opponent_sampling import OpponentSampling
from vom_torchrl.envs.seeding import fit_seed
from vom_torchrl.errors import VomError
from vom_torchrl.extras import check_installed
from vom_torchrl.keys import LEARNER, OPPONENT
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.tasks import TaskSpec, get_task

Backend = Literal["mpe2", "vmas"]
BACKENDS: tuple[str, ...] = get_args(Backend)


def check_backend(backend: str) -> str:
    """``backend``, or a one-line refusal naming the known ones, or the extra it needs (the one place
    this is checked)."""
    if backend not in BACKENDS:
        raise VomError(f"unknown backend {backend!r}; known backends: {', '.join(BACKENDS)}")
    if backend == "vmas":
        check_installed("vmas", "vmas", "backend 'vmas'",
                        instead="run on mpe2: backend=mpe2 (vom run: train.backend=mpe2)")
    return backend


def check_device(device: str, backend: str) -> torch.device:
    """``device`` as a torch device, or a one-line refusal: a name torch does not know, a CUDA
    device this machine does not have, or a device other than the CPU for mpe2 (which steps numpy).
    The one place a device is checked; CPU stays the default everywhere."""
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError):
        raise VomError(f"unknown device {device!r}; use cpu, cuda or cuda:N") from None
    if parsed.type == "cpu":
        return parsed
    if parsed.type != "cuda":
        raise VomError(f"device {device!r}: only cpu and cuda are supported")
    if backend != "vmas":
        raise VomError(f"device {device!r} needs backend vmas: the {backend} backend steps on the CPU")
    if not torch.cuda.is_available():
        raise VomError(f"device {device!r}: torch {torch.__version__} sees no CUDA GPU on this machine")
    if parsed.index is not None and parsed.index >= torch.cuda.device_count():
        raise VomError(f"device {device!r}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return parsed


#: mpe2 batchings: ``vector`` is :class:`BatchedMpe2Env` (the default, fastest); ``serial`` (the
#: reference ``vector`` is tested against) and ``parallel`` are TorchRL's ``SerialEnv``/``ParallelEnv``
#: of ``PettingZooWrapper``; ``none`` is one unbatched ``PettingZooWrapper``.
BATCHING = ("vector", "serial", "parallel", "none")


def group_map(task: TaskSpec) -> dict[str, list[str]]:
    """The learner alone in group ``agent``, the opponents together in group ``opponent``."""
    return {LEARNER: [task.learner], OPPONENT: list(task.opponents)}


def _vmas_env(task: TaskSpec, num_envs: int, seed: int, groups: dict[str, list[str]], device: torch.device) -> EnvBase:
    try:
        from vom_torchrl.envs.vmas_env import VmasEnv
        from vom_torchrl.envs.vmas_scenarios import make_scenario
    except ImportError as err:
        raise VomError(f"the vmas backend needs the optional extra: pip install 'vom-torchrl[vmas]' ({err})") from None
    return VmasEnv(
        scenario=make_scenario(task),
        num_envs=num_envs,
        continuous_actions=True,
        group_map=groups,
        seed=fit_seed(seed),
        device=device,
    )


def resolve_pool(task: TaskSpec, pool: str | Path | OpponentPool) -> OpponentPool:
    """A pool object of ``task`` from a pool, the name of a shipped pool, or a manifest path.

    ``NAME:0,2,3`` (or ``PATH:0,2,3``) takes those members only, see :meth:`OpponentPool.subset`.
    """
    if isinstance(pool, OpponentPool):
        if pool.task.name != task.name:
            raise VomError(f"opponent pool {pool.name!r} was made for task {pool.task.name}, not {task.name}")
        return pool
    text = str(pool)
    if ":" in text:
        base, _, members = text.rpartition(":")
        try:
            ids = [int(i) for i in members.split(",")]
        except ValueError:
            raise VomError(f"pool {text!r}: members after ':' must be integers like 0,1,2") from None
        return resolve_pool(task, base).subset(ids)
    if Path(text).suffix:  # a file name; a bare word names a shipped pool
        return OpponentPool.load(text, task)
    return OpponentPool.shipped(task, text)


def make_env(
    task: str | TaskSpec,
    backend: str = "mpe2",
    num_envs: int = 1,
    pool: str | Path | OpponentPool = "scripted",
    seed: int = 0,
    batching: str = "vector",
    opponent_id: int | Sequence[int] | None = None,
    opponent_probs: Sequence[float] | None = None,
    device: str | torch.device = "cpu",
    switch_prob: float = 0.0,
) -> TransformedEnv:
    """The learner's view of ``task``: only the learner acts; an opponent is drawn per episode.

    Args:
        task: a name from :data:`vom_torchrl.tasks.TASKS`.
        backend: ``"mpe2"`` (PettingZoo, batched by :class:`BatchedMpe2Env` or TorchRL's
            ``SerialEnv``/``ParallelEnv``) or ``"vmas"`` (natively batched; needs the ``vmas`` extra).
        num_envs: sub-environments; the env's batch size is ``[num_envs]``.
        pool: an :class:`OpponentPool`, the name of a shipped pool, or a manifest path.
        seed: seeds the simulator and the opponent schedule.
        batching: mpe2 only: ``"vector"`` (one env stepping all sub-envs in a loop, the fastest),
            ``"serial"`` (TorchRL's ``SerialEnv``, same numbers), ``"parallel"`` (one process per
            sub-env), or ``"none"`` for one unbatched env (``num_envs`` must be 1; batch size ``[]``).
        opponent_id: always play this pool member, or one member per sub-environment.
        opponent_probs: draw members with these probabilities.
        switch_prob: each sub-environment redraws its member at every step with this
            probability (:class:`OpponentSampling`); 0 keeps one member per episode.
        device: where the env steps and its tensors live: ``cpu``, or ``cuda`` for VMAS (the
            pool's members then act on the GPU too).

    Examples:
        >>> env = make_env("predator_prey", num_envs=2)
        >>> env.action_spec.shape
        torch.Size([2, 1, 5])
        >>> env.rollout(3)["next", "agent", "reward"].shape
        torch.Size([2, 3, 1, 1])
    """
    spec = get_task(task)
    check_backend(backend)
    if not isinstance(num_envs, int) or num_envs < 1:
        raise VomError(f"num_envs must be a positive integer, got {num_envs!r}")
    if batching not in BATCHING:
        raise VomError(f"unknown batching {batching!r}; choose one of {', '.join(BATCHING)}")
    if batching == "none" and num_envs != 1:
        raise VomError(f"batching='none' builds one unbatched env, but num_envs={num_envs}")
    checked = check_device(str(device), backend)
    return learner_env(spec, backend, num_envs, resolve_pool(spec, pool), seed, checked, batching, opponent_id,
                       opponent_probs, switch_prob)


def learner_env(
    task: TaskSpec,
    backend: str,
    num_envs: int,
    pool: OpponentPool,
    seed: int,
    device: torch.device,
    batching: str = "vector",
    opponent_id: int | Sequence[int] | None = None,
    opponent_probs: Sequence[float] | None = None,
    switch_prob: float = 0.0,
) -> TransformedEnv:
    """:func:`make_env` from objects a caller resolved and checked once (its task, pool and device),
    looking nothing up again: what the training loop and the commands above it build."""
    sampling = OpponentSampling(pool.to(device), opponent_id=opponent_id, probs=opponent_probs, seed=seed,
                                switch_prob=switch_prob)
    return multi_agent_env(task, backend, num_envs, seed, batching, group_map(task), [sampling], device)


def multi_agent_env(
    task: TaskSpec,
    backend: str,
    num_envs: int,
    seed: int,
    batching: str,
    groups: dict[str, list[str]],
    transforms: Sequence[Transform] = (),
    device: torch.device = torch.device("cpu"),
) -> TransformedEnv:
    """Every agent of ``task`` acting, in ``groups``, with episode flags and ``is_init``; on
    ``device``, which the caller checked (:func:`check_device`: a GPU for VMAS only)."""
    if backend == "vmas":
        base = _vmas_env(task, num_envs, seed, groups, device)
    elif batching == "vector":
        base = BatchedMpe2Env(task, groups, num_envs)
    elif batching == "none":
        base = pettingzoo_env(task, groups)
    else:
        batched = SerialEnv if batching == "serial" else ParallelEnv
        base = batched(num_envs, partial(pettingzoo_env, task, groups))
    steps: list[Transform] = [*transforms, InitTracker()]
    if backend == "mpe2":
        base.set_seed(seed)
    else:
        # VMAS has no horizon of its own here: the step counter truncates episodes as mpe2 does.
        steps.insert(0, StepCounter(max_steps=task.episode_length))
    return TransformedEnv(base, Compose(*steps))


def find_opponent_sampling(env: EnvBase) -> OpponentSampling | None:
    """The :class:`OpponentSampling` transform inside ``env``, or None for an env without one."""
    for transform in getattr(env, "transform", ()):
        if isinstance(transform, OpponentSampling):
            return transform
    return None


def reseed(env: EnvBase, seed: int) -> None:
    """Seed an env: its simulator (with a seed it takes, :func:`fit_seed`) and, where it has one,
    its opponent schedule."""
    env.set_seed(fit_seed(seed))
    sampling = find_opponent_sampling(env)
    if sampling is not None:
        sampling.seed(seed)


def opponent_sampling(env: TransformedEnv) -> OpponentSampling:
    """The :class:`OpponentSampling` transform inside an env built by :func:`make_env`."""
    found = find_opponent_sampling(env)
    if found is None:
        raise VomError("this env has no OpponentSampling transform; build it with vom_torchrl.envs.make_env")
    return found

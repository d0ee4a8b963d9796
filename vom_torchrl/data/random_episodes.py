"""Whole episodes of a uniformly random learner against a pool, laid out for an episode replay.

The inference network learns a function of the learner's own history; a few thousand episodes of
any behaviour teach it that function, where the run's own replay of about a thousand episodes is
memorised instead (docs/design.md). A random learner costs nothing to run and, on VMAS, two
hundred episodes are one batched rollout.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import RandomPolicy

from vom_torchrl.envs.make_env import learner_env
from vom_torchrl.errors import VomError
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.tasks import TaskSpec

#: sub-environments per rollout at most (one VMAS batch; more mpe2 envs than this are slow to build)
MAX_ROLLOUT_ENVS = 200


def random_learner_episodes(
    task: TaskSpec,
    backend: str,
    pool: OpponentPool,
    episodes: int,
    num_envs: int,
    transforms: Callable[[], list[Transform]] = list,
    seed: int = 0,
    device: torch.device = torch.device("cpu"),
) -> Iterator[TensorDictBase]:
    """Yields ``[num_envs, k * episode_length]`` chunks: each column is ``k`` whole episodes in a row,
    each starting at ``is_init``, the shape :meth:`EpisodeReplay.extend` takes.

    ``transforms`` builds what the variant's envs append (the opponent embedding, the previous
    action and reward), so the episodes hold every entry the variant's losses read.

    Examples:
        >>> pool = OpponentPool.shipped(get_task("speaker_listener"), "cyclic3")
        >>> chunks = list(random_learner_episodes(pool.task, "vmas", pool, 8, 4))
        >>> [list(c.shape) for c in chunks]
        [[4, 50]]
    """
    if episodes < num_envs or episodes % num_envs:
        raise VomError(f"warm-start episodes ({episodes}) must be a positive multiple of num_envs ({num_envs})")
    length = task.episode_length
    per_rollout = max(m for m in range(num_envs, max(MAX_ROLLOUT_ENVS, num_envs) + 1, num_envs) if episodes % m == 0)
    env = learner_env(task, backend, per_rollout, pool, seed, device)
    for transform in transforms():
        env.append_transform(transform)
    policy = RandomPolicy(env.full_action_spec)
    k = per_rollout // num_envs
    try:
        for _ in range(episodes // per_rollout):
            with torch.no_grad():
                rollout = env.rollout(length, policy, break_when_any_done=False)
            # rollout index j * num_envs + e becomes the j-th episode of column e
            yield rollout.apply(
                lambda x: x.reshape(k, num_envs, length, *x.shape[2:]).transpose(0, 1).reshape(num_envs, k * length,
                                                                                                 *x.shape[2:]),
                batch_size=[num_envs, k * length],
            )
    finally:
        env.close(raise_if_closed=False)

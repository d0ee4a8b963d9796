"""A lower bound on the memory a training config needs, so that sizes no machine holds are refused
before anything is built (``width=1e11`` would otherwise end in an allocator error from torch).

The bound counts only what is certain to be allocated, in float32: the policy's networks (actor and
twin critics, each with a target copy, a gradient and Adam's two moments), the replay's frames
(both observations, the actions and the opponents' observations and actions that opponent models
read), and each sub-environment's state. It is far below a run's real footprint; a config refused
by it could not have run.
"""

from __future__ import annotations

import os

from vom_torchrl.errors import VomError
from vom_torchrl.tasks import TaskSpec
from vom_torchrl.training.config import TrainConfig

FLOAT = 4
#: copies of every weight: itself, its target, its gradient and Adam's two moments
WEIGHT_COPIES = 5
#: a sub-environment's state, at the least (VMAS holds a few tensors per entity; mpe2 far more)
ENV_BYTES = 1_024


def network_bytes(config: TrainConfig, spec: TaskSpec) -> int:
    """The actor and the twin critics at ``depth`` x ``width``, every weight in its copies."""
    def mlp(inputs: int, outputs: int) -> int:
        hidden = max(config.depth - 1, 0)
        return (inputs + 1) * config.width + hidden * (config.width + 1) * config.width + (config.width + 1) * outputs

    actor = mlp(spec.learner_obs_dim, spec.learner_action_dim)
    critic = mlp(spec.learner_obs_dim + spec.learner_action_dim, 1)
    return FLOAT * WEIGHT_COPIES * (actor + 2 * critic)


def replay_bytes(config: TrainConfig, spec: TaskSpec) -> int:
    frame = 2 * spec.learner_obs_dim + spec.learner_action_dim + 2 + spec.n_opponents * (
        spec.opponent_obs_dim + spec.opponent_action_dim)
    return FLOAT * frame * config.replay_capacity


def required_bytes(config: TrainConfig, spec: TaskSpec) -> dict[str, int]:
    """The lower bound, part by part."""
    return {"networks": network_bytes(config, spec), "replay": replay_bytes(config, spec),
            "envs": ENV_BYTES * (config.num_envs + config.eval_episodes)}


def machine_bytes() -> int:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_memory(config: TrainConfig, spec: TaskSpec) -> None:
    """Refuse, in one line with the estimate, a config whose lower bound passes this machine's memory."""
    parts, have = required_bytes(config, spec), machine_bytes()
    need = sum(parts.values())
    if need > have:
        biggest = max(parts, key=lambda k: parts[k])
        raise VomError(f"this config needs at least {need / 2**30:,.0f} GiB ({biggest}: {parts[biggest] / 2**30:,.0f} "
                       f"GiB; depth {config.depth}, width {config.width}, replay_capacity {config.replay_capacity}, "
                       f"num_envs {config.num_envs}, eval_episodes {config.eval_episodes}); this machine has "
                       f"{have / 2**30:,.0f} GiB")

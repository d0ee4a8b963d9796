"""Returns of scripted reference learners, measured on a run's own evaluation episodes."""

from __future__ import annotations

from typing import Any

from tensordict.nn import TensorDictModule

from vom_torchrl.envs.make_env import resolve_pool
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.reference import centroid_listener, decoding_listener
from vom_torchrl.tasks import get_task
from vom_torchrl.training.evaluate import evaluate
from vom_torchrl.training.loop import EVAL_SEED_OFFSET, make_eval_env


def reference_returns(config: Any) -> dict[str, float]:
    """Floor and ceiling for a speaker-listener run against code speakers; nothing for other tasks.

    Played on the run's evaluation env with its seed, so the numbers line up with its curve.
    """
    spec = get_task(config.task)
    pool = resolve_pool(spec, config.pool)
    if spec.name != "speaker_listener" or pool.kind != "speaker_code":
        return {}
    return evaluation_returns(config, pool, {"centroid listener": centroid_listener(),
                                             "decoding listener": decoding_listener(pool)})


def evaluation_returns(config: Any, pool: OpponentPool, learners: dict[str, TensorDictModule]) -> dict[str, float]:
    """Each fixed learner's mean greedy return on ``config``'s own evaluation episodes (its eval env
    against ``pool``, its seed), the episodes its final greedy return was read on."""
    env = make_eval_env(config, pool)
    seed = config.seed + EVAL_SEED_OFFSET
    returns = {name: evaluate(env, learner.to(config.device), pool.task.episode_length, seed)["eval/return_mean"]
               for name, learner in learners.items()}
    env.close(raise_if_closed=False)
    return returns

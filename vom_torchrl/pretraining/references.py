"""Returns of scripted reference learners, measured on a run's own evaluation episodes."""

from __future__ import annotations

from typing import Any

from vom_torchrl.envs.make_env import resolve_pool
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
    env = make_eval_env(config, pool)
    seed = config.seed + EVAL_SEED_OFFSET
    listeners = {"centroid listener": centroid_listener(), "decoding listener": decoding_listener(pool)}
    return {name: evaluate(env, listener.to(config.device), spec.episode_length, seed)["eval/return_mean"]
            for name, listener in listeners.items()}

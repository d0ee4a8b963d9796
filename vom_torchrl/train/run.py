"""``vom train``: one run of one variant, its names resolved once at the entry.

:func:`resolve` checks a config and looks each of its names up once (task, pool, variant,
learner kind, device); everything below takes those objects. :func:`train` hands them to
:func:`vom_torchrl.training.loop.run`, which knows no variant. :func:`restore` rebuilds a
finished run's learner for playing it again (``vom eval``).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import RandomPolicy

from vom_torchrl.config import check_values, import_modules, load_saved_config
from vom_torchrl.envs.make_env import check_backend, check_device, learner_env, resolve_pool
from vom_torchrl.errors import VomError
from vom_torchrl.extras import check_installed
from vom_torchrl.io import atomic_write_text, folder_lock
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.tasks import TaskSpec, get_task
from vom_torchrl.training.checkpoint import load_checkpoint, run_identity
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.training.evaluate import evaluate
from vom_torchrl.training.logger import FIELDS, MetricsLogger, check_wandb_run_name
from vom_torchrl.training.loop import (
    CHECKPOINT, EVAL_SEED_OFFSET, Setup, TrainResult, finish_run, load_learned, make_eval_env, run, run_dir_of,
)
from vom_torchrl.training.memory import check_memory
from vom_torchrl.training.policy_learners import LearnerFactory, get_learner
from vom_torchrl.training.recurrent_policy import with_recurrent_memory
from vom_torchrl.variants import Variant, get_variant


@dataclass(frozen=True)
class ResolvedRun:
    """A run's config with each of its names looked up once: what the layers below are given."""

    config: TrainConfig
    variant: Variant
    learner: LearnerFactory
    task: TaskSpec
    pool: OpponentPool
    device: torch.device


def check_config(config: TrainConfig) -> tuple[Variant, LearnerFactory, TaskSpec, torch.device]:
    """Refuse a config that cannot run, before anything is built; what its names resolve to,
    the pool aside (a pipeline checks its arms before it has written their pools)."""
    check_values(config)  # a config built in code has not been through load_config
    _check_sizes(config)
    variant = get_variant(config)
    variant.check(config)
    learner = get_learner(config.learner)
    if config.wandb:
        check_installed("wandb", "wandb", "wandb: true", instead="wandb=false")
        check_wandb_run_name(run_dir_of(config).name)
    spec = get_task(config.task)
    check_memory(config, spec)
    check_backend(config.backend)
    return variant, learner, spec, check_device(config.device, config.backend)


def _check_sizes(config: TrainConfig) -> None:
    """The keys that must agree with each other."""
    if config.frames_per_batch % config.num_envs:
        raise VomError(f"frames_per_batch ({config.frames_per_batch}) "
                       f"must be a multiple of num_envs ({config.num_envs})")
    if config.checkpoint_every % config.frames_per_batch:
        raise VomError(f"checkpoint_every ({config.checkpoint_every}) "
                       f"must be a multiple of frames_per_batch ({config.frames_per_batch})")
    if config.gumbel_temperature_end is not None and config.gumbel_anneal_frames < 1:
        raise VomError("gumbel_temperature_end anneals over gumbel_anneal_frames, which must then be at least 1")
    gumbel = {k: getattr(config, k) for k in ("gumbel_temperature", "gumbel_temperature_end", "gumbel_anneal_frames")}
    if config.learner != "gumbel_td3" and gumbel != {k: getattr(TrainConfig, k) for k in gumbel}:
        raise VomError(f"{', '.join(k for k in gumbel if gumbel[k] != getattr(TrainConfig, k))} set the Gumbel-softmax "
                       f"actor of learner gumbel_td3; learner {config.learner} has none")
    if config.convention_weight or config.convention is not None:
        raise VomError("convention_weight and convention shape the teams of vom pretrain-pool; a learner trains on "
                       "the task's reward")
    if config.recurrent and config.learner != "gumbel_td3":
        raise VomError(f"recurrent: true builds gumbel_td3's recurrent actor and critics; learner {config.learner} "
                       "has none (set recurrent=false or learner=gumbel_td3)")
    if config.batch_size > config.replay_capacity:
        raise VomError(f"batch_size {config.batch_size} "
                       f"is larger than the replay holds ({config.replay_capacity} frames)")


def resolve(config: TrainConfig) -> ResolvedRun:
    """:func:`check_config`, and the pool: every name of the run looked up, once."""
    variant, learner, spec, device = check_config(config)
    return ResolvedRun(config, variant, learner, spec, resolve_pool(spec, config.pool), device)


def variant_context(run: ResolvedRun) -> Context:
    """The variant's context, built right after seeding torch with ``config.seed`` (it may build
    networks of its own) and inside torch's default-device context: every network a variant or
    learner builds, a user's too, is made where it will run, with no ``.to()`` that could leave an
    optimiser holding stale tensors."""
    torch.manual_seed(run.config.seed)
    with torch.device(run.device):
        context = run.variant.context(run.pool, run.config)
        return with_recurrent_memory(context, run.task, run.config) if run.config.recurrent else context


def build_setup(run: ResolvedRun, context: Context) -> Setup:
    """The learner against the run's pool, conditioned on its variant's ``context``, trained by
    its learner kind; networks, envs and replays on the run's device."""
    config, spec = run.config, run.task
    with torch.device(run.device):  # as in variant_context
        policy, learner = run.learner(config, spec, context)
    env = learner_env(spec, config.backend, config.num_envs, run.pool, config.seed, run.device,
                      switch_prob=config.switch_prob)
    eval_env = make_eval_env(config, run.pool)
    for built in (env, eval_env):
        for transform in context.env_transforms():
            built.append_transform(transform)
    return Setup(env, eval_env, policy, [learner, *context.auxiliaries(learner)], spec.name, spec.episode_length,
                 run.pool, env_transforms=context.env_transforms)


def learner_setup(config: TrainConfig) -> Setup:
    """What ``config`` trains, resolved and built in one call (a run played again, a benchmark)."""
    resolved = resolve(config)
    return build_setup(resolved, variant_context(resolved))


def train(config: TrainConfig, resume: bool = False) -> TrainResult:
    """Train ``config.variant`` on ``config.task``; with ``resume`` continue the run in ``run_dir``.

    The variant's context (its opponent model, its inference network) is built once, here.
    """
    import_modules(config.imports)
    resolved = resolve(config)
    torch.set_num_threads(config.threads)
    if not resolved.variant.learns:
        return play_only(resolved)
    context = variant_context(resolved)
    return run(config, lambda _: build_setup(resolved, context), resume)


def play_only(run: ResolvedRun) -> TrainResult:
    """A variant that does not learn (random): its return on the evaluation episodes, logged at the
    first and the last frame so that it draws as a flat line beside the learning curves."""
    config = run.config
    run_dir = run_dir_of(config)
    started = time.perf_counter()
    eval_env = make_eval_env(config, run.pool)
    torch.manual_seed(config.seed)
    metrics = evaluate(eval_env, RandomPolicy(eval_env.full_action_spec), run.task.episode_length,
                       config.seed + EVAL_SEED_OFFSET)
    eval_env.close(raise_if_closed=False)
    torch.set_num_threads(config.threads)
    with folder_lock(run_dir, "run folder"):
        atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
        atomic_write_text(run_dir / "metrics.csv", ",".join(FIELDS) + "\n")  # a random run is replayed whole
        logger = MetricsLogger(run_dir, asdict(config), config.wandb, config.wandb_project)
        for frames in (0, config.total_frames):
            logger.log_metrics(metrics, step=frames)
        logger.close()
        return finish_run(TrainResult(run_dir, config.total_frames, 0, metrics, time.perf_counter() - started))


def restore(run_dir: str | Path, **changes) -> tuple[TrainConfig, Setup]:
    """A run's learner rebuilt from its ``config.yaml`` and last checkpoint, ready to be played.

    ``changes`` replace config keys that do not change what was learned, e.g. ``eval_episodes``
    to play more evaluation episodes at once.
    """
    run_dir = Path(run_dir)
    if not (run_dir / CHECKPOINT).is_file():
        raise VomError(f"no {CHECKPOINT} in {run_dir}: is it a run folder of a learning variant?")
    config = load_saved_config(TrainConfig(), run_dir / "config.yaml", [f"{k}={v}" for k, v in changes.items()])
    resolved = resolve(config)
    state = trained_state(run_dir, resolved.pool)
    setup = build_setup(resolved, variant_context(resolved))
    load_learned(setup, state, run_dir / CHECKPOINT)
    return config, setup


def trained_state(run_dir: Path, pool: OpponentPool) -> dict:
    """A run's last checkpoint, checked against the run as trained (its ``config.yaml``, against
    ``pool``), not as it is replayed."""
    trained = load_saved_config(TrainConfig(), run_dir / "config.yaml")
    return load_checkpoint(run_dir / CHECKPOINT, run_identity(trained, pool))

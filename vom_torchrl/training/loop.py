"""One training loop for every variant: collect, replay, update, evaluate, log, checkpoint.

Determinism across kills: the loop runs in *segments* of ``checkpoint_every`` frames. Each segment
starts by reseeding torch, the simulator and the opponent schedule from ``(seed, segment)`` and by
building a fresh collector, and ends by writing a checkpoint. A resumed run therefore replays
exactly what the uninterrupted run would have done from the same segment on: same seed, same
machine, same numbers, and at most one segment of work is lost to a kill.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch.nn.utils import clip_grad_norm_
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import RandomPolicy
from torchrl.objectives import SoftUpdate
from tqdm import tqdm

from vom_torchrl.data.replay import make_transition_replay
from vom_torchrl.envs.make_env import BACKENDS, make_env, resolve_pool
from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write_text
from vom_torchrl.modules import make_actor, make_critic
from vom_torchrl.objectives import GumbelTD3Loss
from vom_torchrl.tasks import get_task
from vom_torchrl.training.auxiliary import Auxiliary
from vom_torchrl.training.checkpoint import load_checkpoint, run_identity, save_checkpoint
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.evaluate import evaluate, reseed
from vom_torchrl.training.logger import FIELDS, MetricsLogger
from vom_torchrl.training.variants import check_variant_keys, get_variant

CHECKPOINT = "checkpoint.pt"
RESULT = "result.json"
#: the eval env's seed is offset so that its episodes never coincide with training episodes
EVAL_SEED_OFFSET = 1_000_003


@dataclass
class TrainResult:
    run_dir: Path
    frames: int
    updates: int
    final_eval: dict[str, float]
    wall_clock_s: float


@dataclass
class Models:
    """The trained actor with its loss, target updater and one optimiser per network."""

    actor: TensorDictModuleBase
    loss: GumbelTD3Loss
    updater: SoftUpdate
    opt_actor: torch.optim.Optimizer
    opt_critic: torch.optim.Optimizer


@dataclass
class Setup:
    """What one job trains, built either by a variant (a learner against a pool) or by pool
    pretraining (a team of opponents); the loop itself does not care which."""

    env: EnvBase
    eval_env: EnvBase
    policy: TensorDictModuleBase  # what acts in ``env``: the actor, plus any scripted parts
    models: Models
    reward_key: NestedKey = ("agent", "reward")
    id_key: NestedKey | None = "opponent_id"
    auxiliaries: list[Auxiliary] = field(default_factory=list)


def make_models(config: TrainConfig, actor: TensorDictModuleBase, critic: TensorDictModuleBase, **keys: NestedKey) -> Models:
    """Wrap an actor and a critic into a ``GumbelTD3Loss`` (``keys`` go to ``set_keys``)."""
    loss = GumbelTD3Loss(
        actor, critic, logit_regularization=config.logit_regularization, normalize_rewards=config.normalize_rewards
    )
    if keys:
        loss.set_keys(**keys)
    loss.make_value_estimator(gamma=config.gamma)
    return Models(
        actor=actor,
        loss=loss,
        updater=SoftUpdate(loss, tau=config.tau),
        opt_actor=torch.optim.Adam(list(loss.actor_network_params.values(True, True)), lr=config.lr_actor, foreach=True),
        opt_critic=torch.optim.Adam(list(loss.qvalue_network_params.values(True, True)), lr=config.lr_critic, foreach=True),
    )


def check_config(config: TrainConfig) -> None:
    """Refuse a config that cannot run, before anything is built."""
    get_task(config.task)
    if config.backend not in BACKENDS:
        raise VomError(f"unknown backend {config.backend!r}; known backends: {', '.join(BACKENDS)}")
    positive = ("num_envs", "total_frames", "frames_per_batch", "batch_size", "replay_capacity",
                "actor_update_every", "eval_every", "eval_episodes", "checkpoint_every", "depth", "width", "threads")
    for key in positive:
        if getattr(config, key) < 1:
            raise VomError(f"{key} must be at least 1, got {getattr(config, key)}")
    for key in ("inference_warm_start_episodes", "inference_warm_start_updates"):
        if getattr(config, key) < 0:
            raise VomError(f"{key} must be at least 0, got {getattr(config, key)}")
    if config.inference_warm_start_episodes % config.num_envs:
        raise VomError(f"inference_warm_start_episodes ({config.inference_warm_start_episodes}) must be a multiple "
                       f"of num_envs ({config.num_envs})")
    if config.inference_warm_start_updates and not config.inference_warm_start_episodes:
        raise VomError("inference_warm_start_updates needs inference_warm_start_episodes to train on")
    if config.inference_batch_episodes is not None and config.inference_batch_episodes < 1:
        raise VomError(f"inference_batch_episodes must be at least 1 (or null), got {config.inference_batch_episodes}")
    if config.updates_per_batch < 1:
        raise VomError(f"updates_per_batch must be at least 1 (an update ratio of zero never learns), got {config.updates_per_batch}")
    if config.frames_per_batch % config.num_envs:
        raise VomError(f"frames_per_batch ({config.frames_per_batch}) must be a multiple of num_envs ({config.num_envs})")
    if config.checkpoint_every % config.frames_per_batch:
        raise VomError(f"checkpoint_every ({config.checkpoint_every}) must be a multiple of frames_per_batch ({config.frames_per_batch})")
    if config.batch_size > config.replay_capacity:
        raise VomError(f"batch_size {config.batch_size} is larger than the replay holds ({config.replay_capacity} frames)")
    check_variant_keys(config)


def make_eval_env(config: TrainConfig, pool) -> EnvBase:
    """``eval_episodes`` sub-environments with the pool's members spread evenly over them."""
    return make_env(config.task, config.backend, config.eval_episodes, pool, seed=config.seed,
                    opponent_id=[i % len(pool) for i in range(config.eval_episodes)])


def default_run_dir(config: TrainConfig) -> Path:
    return Path("runs") / f"{config.task}-{config.variant}-{config.backend}-s{config.seed}"


def learner_setup(config: TrainConfig) -> Setup:
    """A learner against the pool, conditioned on its variant's context."""
    spec = get_task(config.task)
    pool = resolve_pool(spec.name, config.pool)
    torch.manual_seed(config.seed)  # before the variant: it may build networks of its own
    context = get_variant(config.variant, pool, config)
    obs_dim, heads = spec.learner_obs_dim, spec.learner_action_heads
    actor = make_actor(obs_dim, heads, context.keys, context.dim, config.depth, config.width)
    critic: TensorDictModuleBase = make_critic(obs_dim, sum(heads), context.keys, context.dim, config.depth, config.width)
    policy = actor
    if context.module is not None:
        policy = TensorDictSequential(context.module, *actor.module)
        actor = TensorDictSequential(context.actor_module or context.module, *actor.module)
        critic = TensorDictSequential(context.module, critic)
    env = make_env(spec.name, config.backend, config.num_envs, pool, seed=config.seed)
    eval_env = make_eval_env(config, pool)
    for built in (env, eval_env):
        for transform in context.env_transforms():
            built.append_transform(transform)
    return Setup(env, eval_env, policy, make_models(config, actor, critic), auxiliaries=context.auxiliaries())


def _update(models: Models, batch, config: TrainConfig, update_index: int) -> dict[str, float]:
    out = models.loss(batch)
    for key in ("loss_actor", "loss_qvalue"):
        if not torch.isfinite(out[key]):
            raise VomError(f"non-finite {key} ({out[key].item()}) at update {update_index}; the last good checkpoint is kept")
    # The two losses touch disjoint parameters (see GumbelTD3Loss), so one backward serves both;
    # it must come before either step, since the actor loss reads the critics' current weights.
    models.opt_critic.zero_grad()
    models.opt_actor.zero_grad()
    (out["loss_qvalue"] + out["loss_actor"]).backward()
    clip_grad_norm_(models.opt_critic.param_groups[0]["params"], config.grad_clip, foreach=True)
    models.opt_critic.step()
    if update_index % config.actor_update_every == 0:
        clip_grad_norm_(models.opt_actor.param_groups[0]["params"], config.grad_clip, foreach=True)
        models.opt_actor.step()
    models.updater.step()
    return {k: out[k].item() for k in ("loss_actor", "loss_qvalue", "loss_logits", "pred_value")}


def train(config: TrainConfig, resume: bool = False) -> TrainResult:
    """Train ``config.variant`` on ``config.task``; with ``resume`` continue the run in ``run_dir``."""
    check_config(config)
    context = get_variant(config.variant, resolve_pool(config.task, config.pool), config)  # a bad variant stops here
    torch.set_num_threads(config.threads)
    if not context.learns:
        return play_only(config)
    return run(config, learner_setup, resume)


def play_only(config: TrainConfig) -> TrainResult:
    """A variant that does not learn (random): its return on the evaluation episodes, logged at the
    first and the last frame so that it draws as a flat line beside the learning curves."""
    spec = get_task(config.task)
    pool = resolve_pool(spec.name, config.pool)
    run_dir = Path(config.run_dir) if config.run_dir else default_run_dir(config)
    started = time.perf_counter()
    eval_env = make_eval_env(config, pool)
    torch.manual_seed(config.seed)
    metrics = evaluate(eval_env, RandomPolicy(eval_env.full_action_spec), spec.episode_length,
                       config.seed + EVAL_SEED_OFFSET)
    eval_env.close(raise_if_closed=False)
    torch.set_num_threads(config.threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
    atomic_write_text(run_dir / "metrics.csv", ",".join(FIELDS) + "\n")  # a random run is replayed whole
    logger = MetricsLogger(run_dir, asdict(config), config.wandb, config.wandb_project)
    for frames in (0, config.total_frames):
        logger.log(frames, metrics)
    logger.close()
    return _finish(TrainResult(run_dir, config.total_frames, 0, metrics, time.perf_counter() - started))


def _finish(result: TrainResult) -> TrainResult:
    """Mark a run finished: ``result.json`` appears only once its last evaluation is in."""
    summary = {"frames": result.frames, "updates": result.updates, "wall_clock_s": result.wall_clock_s,
               "final_eval": result.final_eval}
    atomic_write_text(result.run_dir / RESULT, json.dumps(summary, indent=2) + "\n")
    return result


def restore(run_dir: str | Path, **changes) -> tuple[TrainConfig, Setup]:
    """A run's learner rebuilt from its ``config.yaml`` and last checkpoint, ready to be played.

    ``changes`` replace config keys that do not change what was learned, e.g. ``eval_episodes``
    to play more evaluation episodes at once.
    """
    from vom_torchrl.config import load_config

    run_dir = Path(run_dir)
    if not (run_dir / CHECKPOINT).is_file():
        raise VomError(f"no {CHECKPOINT} in {run_dir}: is it a run folder of a learning variant?")
    config = load_config(TrainConfig(), run_dir / "config.yaml", [f"{k}={v}" for k, v in changes.items()])
    state = load_checkpoint(run_dir / CHECKPOINT, run_identity(config))
    setup = learner_setup(config)
    load_learned(setup, state, run_dir / CHECKPOINT)
    return config, setup


def load_learned(setup: Setup, state: dict, path: Path) -> None:
    """The learned weights of a checkpoint into ``setup``; a checkpoint of other shapes (say, an
    opponent model with another embedding size now sits at the run's path) is refused."""
    try:
        setup.models.loss.load_state_dict(state["loss"])
        for aux in setup.auxiliaries:
            aux.loss.load_state_dict(state["auxiliaries"][aux.name]["loss"])
    except (RuntimeError, KeyError) as err:
        raise VomError(f"checkpoint {path} does not fit the networks its config builds "
                       f"(embedding size or network sizes changed?): {str(err).strip().splitlines()[0]}") from None


def read_result(run_dir: str | Path) -> dict | None:
    """A finished run's summary (``result.json``), or None while it is unfinished."""
    path = Path(run_dir) / RESULT
    return json.loads(path.read_text()) if path.is_file() else None


def run(config: TrainConfig, build: Callable[[TrainConfig], Setup], resume: bool = False) -> TrainResult:
    """The loop: ``build(config)`` says what to train; this collects, updates, evaluates, logs and
    checkpoints it, segment by segment."""
    spec = get_task(config.task)
    run_dir = Path(config.run_dir) if config.run_dir else default_run_dir(config)
    checkpoint_path = run_dir / CHECKPOINT
    identity = run_identity(config)
    if checkpoint_path.exists() and not resume:
        raise VomError(f"{run_dir} already holds a run: pass --resume to continue it, or choose another run_dir")
    state = load_checkpoint(checkpoint_path, identity) if resume else None
    (run_dir / RESULT).unlink(missing_ok=True)  # a resumed run is unfinished until it ends again

    setup = build(config)
    models, env, eval_env = setup.models, setup.env, setup.eval_env
    replay = make_transition_replay(config.replay_capacity, config.batch_size)
    frames = updates = 0
    elapsed_before = 0.0  # wall clock of earlier sittings: a resumed run reports its whole time
    if state is not None:
        load_learned(setup, state, checkpoint_path)
        models.opt_actor.load_state_dict(state["opt_actor"])
        models.opt_critic.load_state_dict(state["opt_critic"])
        replay.load_state_dict(state["replay"])
        for aux in setup.auxiliaries:
            aux.optimiser.load_state_dict(state["auxiliaries"][aux.name]["optimiser"])
            aux.replay.load_state_dict(state["auxiliaries"][aux.name]["replay"])
        frames, updates = state["frames"], state["updates"]
        elapsed_before = state.get("wall_clock_s", 0.0)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
    logger = MetricsLogger(run_dir, asdict(config), config.wandb, config.wandb_project)
    if resume:
        logger.truncate(frames)

    eval_seed = config.seed + EVAL_SEED_OFFSET

    def greedy_eval() -> dict[str, float]:
        return evaluate(eval_env, setup.policy, spec.episode_length,
                        eval_seed, setup.reward_key, setup.id_key)

    started, start_frames = time.perf_counter(), frames
    last_eval: dict[str, float] = {}
    if frames == 0:
        warm = {k: v for aux in setup.auxiliaries for k, v in aux.warm_start().items()}
        last_eval = greedy_eval()
        logger.log(0, {**warm, **last_eval})
    bar = tqdm(total=config.total_frames, initial=frames, unit="frame", disable=not config.progress,
               desc=f"{config.variant} on {spec.name}")
    try:
        while frames < config.total_frames:
            segment = frames // config.checkpoint_every
            segment_frames = min(config.checkpoint_every, config.total_frames - frames)
            torch.set_num_threads(config.threads)  # closing a batched env may have changed it
            torch.manual_seed(config.seed * 100_003 + segment)
            reseed(env, config.seed * 100_003 + segment)
            # An endless collector, stopped by hand: one that reaches its total_frames closes the env,
            # and closing a SerialEnv resets torch's thread count behind our back.
            collector = Collector(
                env, setup.policy, frames_per_batch=config.frames_per_batch, total_frames=-1,
                init_random_frames=max(0, config.warmup_frames - frames),
            )
            segment_end = frames + segment_frames
            for batch in collector:
                replay.extend(batch)
                for aux in setup.auxiliaries:
                    aux.store(batch)
                frames += batch.numel()
                tick = time.perf_counter()
                metrics = {"train/reward": batch["next", setup.reward_key].mean().item()}
                for aux in setup.auxiliaries:
                    metrics.update(aux.observe(batch))
                if frames >= config.warmup_frames and len(replay) >= config.batch_size:
                    losses = [
                        {**_update(models, replay.sample(), config, updates + i),
                         **{k: v for aux in setup.auxiliaries if aux.ready() for k, v in aux.update().items()}}
                        for i in range(config.updates_per_batch)
                    ]
                    updates += config.updates_per_batch
                    metrics.update({k if "/" in k else f"train/{k}": sum(d[k] for d in losses) / len(losses) for k in losses[0]})
                    metrics["timers/updates_per_second"] = config.updates_per_batch / (time.perf_counter() - tick)
                metrics["timers/frames_per_second"] = (frames - start_frames) / (time.perf_counter() - started)
                if frames // config.eval_every > (frames - batch.numel()) // config.eval_every:
                    last_eval = greedy_eval()
                    metrics.update(last_eval)
                logger.log(frames, metrics)
                bar.update(batch.numel())
                bar.set_postfix(eval_return=f"{last_eval.get('eval/return_mean', math.nan):.2f}", updates=updates)
                if frames >= segment_end:
                    break
            collector.shutdown(close_env=False)
            save_checkpoint(checkpoint_path, {
                "identity": identity, "frames": frames, "updates": updates,
                "wall_clock_s": elapsed_before + time.perf_counter() - started,
                "loss": models.loss.state_dict(),
                "opt_actor": models.opt_actor.state_dict(), "opt_critic": models.opt_critic.state_dict(),
                "replay": replay.state_dict(),
                "auxiliaries": {aux.name: aux.state_dict() for aux in setup.auxiliaries},
            })
    finally:
        bar.close()
        logger.close()
        env.close(raise_if_closed=False)
    if not last_eval:
        last_eval = greedy_eval()
    eval_env.close(raise_if_closed=False)
    torch.set_num_threads(config.threads)  # closing a SerialEnv resets torch's thread count
    return _finish(TrainResult(run_dir, frames, updates, last_eval, elapsed_before + time.perf_counter() - started))

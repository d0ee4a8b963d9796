"""One training loop for every variant: collect, replay, update, evaluate, log, checkpoint.

Determinism across kills: the loop runs in *segments* of ``checkpoint_every`` frames. Each segment
starts by reseeding torch, the simulator and the opponent schedule from ``(seed, segment)`` and by
building a fresh collector, and ends by writing a checkpoint. A resumed run therefore replays
exactly what the uninterrupted run would have done from the same segment on: same seed, same
machine, same numbers, and at most one segment of work is lost to a kill. A run with a
``time_limit_s`` is the exception: the batch it stops at depends on how fast the machine is.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import RandomPolicy
from tqdm import tqdm

from vom_torchrl.config import check_values, import_modules
from vom_torchrl.envs.seeding import segment_seed
from vom_torchrl.envs.make_env import check_backend, check_device, make_env, resolve_pool
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import check_installed
from vom_torchrl.io import atomic_write_text, folder_lock, read_manifest, remove_stale_temp_files
from vom_torchrl.keys import OPPONENT_ID, REWARD
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.provenance import code_version
from vom_torchrl.tasks import get_task
from vom_torchrl.training.checkpoint import RESUMABLE_KEYS, load_checkpoint, run_identity, save_checkpoint
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.evaluate import evaluate, reseed
from vom_torchrl.training.learner import Learner, first_non_finite, mean_outputs
from vom_torchrl.training.memory import check_memory
from vom_torchrl.training.logger import FIELDS, MetricsLogger, check_wandb_run_name, read_metrics
from vom_torchrl.training.policy_learners import POLICY, get_learner
from vom_torchrl.training.variants import Context, get_variant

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
    eval_s: float = 0.0  # of which greedy evaluation


@dataclass
class Setup:
    """What one job trains, built either by a variant (a learner against a pool) or by pool
    pretraining (a team of opponents); the loop itself does not care which.

    ``learners`` are stepped in order at every update; the first is the policy's.
    """

    env: EnvBase
    eval_env: EnvBase
    policy: TensorDictModuleBase  # what acts in ``env``: the actor, plus any scripted parts
    learners: list[Learner]
    reward_key: NestedKey = REWARD
    id_key: NestedKey | None = OPPONENT_ID
    # what the variant adds to an env, with the networks this setup trains: another env (other
    # opponents, other seeds) the trained agent is played in needs them too (``vom eval``)
    env_transforms: Callable[[], list[Transform]] = list

    @property
    def learner(self) -> Learner:
        """The policy's learner."""
        return self.learners[0]


def check_config(config: TrainConfig) -> None:
    """Refuse a config that cannot run, before anything is built."""
    get_task(config.task)
    check_backend(config.backend)
    check_device(config.device, config.backend)
    check_values(config)  # a config built in code has not been through load_config
    if config.frames_per_batch % config.num_envs:
        raise VomError(f"frames_per_batch ({config.frames_per_batch}) "
                       f"must be a multiple of num_envs ({config.num_envs})")
    if config.checkpoint_every % config.frames_per_batch:
        raise VomError(f"checkpoint_every ({config.checkpoint_every}) "
                       f"must be a multiple of frames_per_batch ({config.frames_per_batch})")
    get_learner(config.learner)
    if config.gumbel_temperature_end is not None and config.gumbel_anneal_frames < 1:
        raise VomError("gumbel_temperature_end anneals over gumbel_anneal_frames, which must then be at least 1")
    gumbel = {k: getattr(config, k) for k in ("gumbel_temperature", "gumbel_temperature_end", "gumbel_anneal_frames")}
    if config.learner != "gumbel_td3" and gumbel != {k: getattr(TrainConfig, k) for k in gumbel}:
        raise VomError(f"{', '.join(k for k in gumbel if gumbel[k] != getattr(TrainConfig, k))} set the Gumbel-softmax "
                       f"actor of learner gumbel_td3; learner {config.learner} has none")
    check_memory(config, get_task(config.task))
    if config.batch_size > config.replay_capacity:
        raise VomError(f"batch_size {config.batch_size} "
                       f"is larger than the replay holds ({config.replay_capacity} frames)")
    if config.wandb:
        check_installed("wandb", "wandb", "wandb: true", instead="wandb=false")
        check_wandb_run_name(run_dir_of(config).name)
    get_variant(config).check(config)


def make_eval_env(config: TrainConfig, pool: OpponentPool) -> EnvBase:
    """``eval_episodes`` sub-environments with the pool's members spread evenly over them."""
    return make_env(pool.task, config.backend, config.eval_episodes, pool, seed=config.seed,
                    opponent_id=[i % len(pool) for i in range(config.eval_episodes)], device=config.device,
                    switch_prob=config.switch_prob)


def run_dir_of(config: TrainConfig) -> Path:
    """``config.run_dir``, or ``runs/TASK-VARIANT-BACKEND-sSEED`` when it is not set."""
    return (Path(config.run_dir) if config.run_dir
            else Path("runs") / f"{config.task}-{config.variant}-{config.backend}-s{config.seed}")


def learner_setup(config: TrainConfig, pool: OpponentPool | None = None, context: Context | None = None) -> Setup:
    """A learner against the pool (resolved here unless given; it carries its task), conditioned on
    its variant's context (built here unless given, right after seeding torch with
    ``config.seed``), trained by ``config.learner``; networks, envs and replays on ``config.device``."""
    pool = pool if pool is not None else resolve_pool(config.task, config.pool)
    spec = pool.task
    context = context if context is not None else variant_context(config, pool)
    with torch.device(config.device):  # as in variant_context
        policy, learner = get_learner(config.learner)(config, spec, context)
    env = make_env(spec, config.backend, config.num_envs, pool, seed=config.seed, device=config.device,
                   switch_prob=config.switch_prob)
    eval_env = make_eval_env(config, pool)
    for built in (env, eval_env):
        for transform in context.env_transforms():
            built.append_transform(transform)
    return Setup(env, eval_env, policy, [learner, *context.auxiliaries(learner)],
                 env_transforms=context.env_transforms)


def variant_context(config: TrainConfig, pool: OpponentPool) -> Context:
    """The variant's context, built right after seeding torch with ``config.seed`` (it may build
    networks of its own) and inside torch's default-device context: every network a variant or
    learner builds, a user's too, is made where it will run, with no ``.to()`` that could leave an
    optimiser holding stale tensors."""
    torch.manual_seed(config.seed)
    with torch.device(config.device):
        return get_variant(config).context(pool, config)


def update_learners(learners: list[Learner], first_update: int, count: int) -> dict[str, float]:
    """``count`` of the loop's updates, each stepping every learner due at it, in order (a
    learner's own updates are numbered ``index // every``, which its optimiser groups read); their
    mean outputs, read once, or a one-line stop at the first non-finite ``loss_*`` term."""
    indices = range(first_update, first_update + count)
    outputs: dict[str, list] = {learner.name: [] for learner in learners}
    for index in indices:
        for learner in learners:
            if learner.due(index):
                outputs[learner.name].append(learner.update(index // learner.every))
    metrics = {}
    for learner in learners:
        if not outputs[learner.name]:
            continue
        stacked = torch.stack(outputs[learner.name])  # one stack serves the check and the means
        bad = first_non_finite(stacked, [index for index in indices if learner.due(index)])
        if bad is not None:
            raise VomError(f"non-finite {bad[0]} of the {learner.name} learner ({bad[2]}) at update {bad[1]}; "
                           "the last good checkpoint is kept")
        metrics.update(mean_outputs(stacked, "train" if learner.name == POLICY else learner.name))
    return metrics


def train(config: TrainConfig, resume: bool = False) -> TrainResult:
    """Train ``config.variant`` on ``config.task``; with ``resume`` continue the run in ``run_dir``.

    The variant's context (its opponent model, its inference network) is built once, here.
    """
    import_modules(config.imports)
    check_config(config)
    pool = resolve_pool(config.task, config.pool)
    variant = get_variant(config)
    torch.set_num_threads(config.threads)
    if not variant.learns:
        return play_only(config, pool)
    context = variant_context(config, pool)
    return run(config, lambda built: learner_setup(built, pool, context), resume)


def play_only(config: TrainConfig, pool: OpponentPool) -> TrainResult:
    """A variant that does not learn (random): its return on the evaluation episodes, logged at the
    first and the last frame so that it draws as a flat line beside the learning curves."""
    spec = pool.task
    run_dir = run_dir_of(config)
    started = time.perf_counter()
    eval_env = make_eval_env(config, pool)
    torch.manual_seed(config.seed)
    metrics = evaluate(eval_env, RandomPolicy(eval_env.full_action_spec), spec.episode_length,
                       config.seed + EVAL_SEED_OFFSET)
    eval_env.close(raise_if_closed=False)
    torch.set_num_threads(config.threads)
    with folder_lock(run_dir, "run folder"):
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
               "eval_s": result.eval_s, "final_eval": result.final_eval, "code": code_version()}
    atomic_write_text(result.run_dir / RESULT, json.dumps(summary, indent=2) + "\n")
    return result


def restore(run_dir: str | Path, **changes) -> tuple[TrainConfig, Setup]:
    """A run's learner rebuilt from its ``config.yaml`` and last checkpoint, ready to be played.

    ``changes`` replace config keys that do not change what was learned, e.g. ``eval_episodes``
    to play more evaluation episodes at once.
    """
    from vom_torchrl.config import load_saved_config

    run_dir = Path(run_dir)
    if not (run_dir / CHECKPOINT).is_file():
        raise VomError(f"no {CHECKPOINT} in {run_dir}: is it a run folder of a learning variant?")
    state = trained_state(run_dir)
    config = load_saved_config(TrainConfig(), run_dir / "config.yaml", [f"{k}={v}" for k, v in changes.items()])
    setup = learner_setup(config)
    load_learned(setup, state, run_dir / CHECKPOINT)
    return config, setup


def trained_state(run_dir: Path) -> dict:
    """A run's last checkpoint, checked against the run as trained (its ``config.yaml``), not as
    it is replayed."""
    from vom_torchrl.config import load_saved_config

    trained = load_saved_config(TrainConfig(), run_dir / "config.yaml")
    return load_checkpoint(run_dir / CHECKPOINT, run_identity(trained))


def load_learned(setup: Setup, state: dict, path: Path) -> None:
    """The learned weights of a checkpoint into ``setup``; a checkpoint of other shapes (say, an
    opponent model with another embedding size now sits at the run's path) is refused."""
    try:
        for learner in setup.learners:
            learner.loss.load_state_dict(state["learners"][learner.name]["loss"])
    except (RuntimeError, KeyError) as err:
        raise VomError(f"checkpoint {path} does not fit the networks its config builds "
                       f"(embedding size or network sizes changed?): {first_line(err)}") from None


def read_result(run_dir: str | Path) -> dict | None:
    """A finished run's summary (``result.json``), or None while it is unfinished."""
    path = Path(run_dir) / RESULT
    return read_manifest(path, "run result") if path.is_file() else None


def spent_budget(result: dict, config: TrainConfig) -> bool:
    """Whether a finished run's summary has used up ``config``'s budgets (a grown one resumes it)."""
    training_s = result["wall_clock_s"] - result.get("eval_s", 0.0)
    return result["frames"] >= config.total_frames or (
        config.time_limit_s is not None and training_s >= config.time_limit_s)


def run(config: TrainConfig, build: Callable[[TrainConfig], Setup], resume: bool = False) -> TrainResult:
    """The loop: ``build(config)`` says what to train; this collects, updates, evaluates, logs and
    checkpoints it, segment by segment, holding the run folder's lock throughout (one writer)."""
    run_dir = run_dir_of(config)
    if resume and not (run_dir / CHECKPOINT).is_file():  # before the lock makes the folder
        raise VomError(f"checkpoint not found: {run_dir / CHECKPOINT}; nothing to resume (leave out --resume to start)")
    with folder_lock(run_dir, "run folder"):
        remove_stale_temp_files(run_dir)  # what a write cut by a kill left behind
        return _run(config, run_dir, build, resume)


def check_metrics_reach(path: Path, frames: int) -> None:
    """Refuse a resume whose ``metrics.csv`` is damaged, missing or ends before the checkpoint's
    ``frames``: the rows lost would be gone for good once the run went on from the checkpoint."""
    if not path.is_file():
        raise VomError(f"{path} is missing, but the checkpoint is at frame {frames}: its rows would be lost; "
                       "restore it from a copy or start the run again")
    rows = read_metrics(path)
    last = max((int(r["frames"]) for r in rows), default=0)
    if last < frames:
        raise VomError(f"{path} ends at frame {last}, but the checkpoint is at frame {frames}: rows were lost "
                       "(a file cut short?); restore it from a copy or start the run again")


def _run(config: TrainConfig, run_dir: Path, build: Callable[[TrainConfig], Setup], resume: bool) -> TrainResult:
    spec = get_task(config.task)
    checkpoint_path = run_dir / CHECKPOINT
    identity = run_identity(config)
    if checkpoint_path.exists() and not resume:
        raise VomError(f"{run_dir} already holds a run: pass --resume to continue it, or choose another run_dir")
    state = load_checkpoint(checkpoint_path, identity, RESUMABLE_KEYS) if resume else None
    if resume:
        check_metrics_reach(run_dir / "metrics.csv", state["frames"])  # before anything is rewritten
    for key, (then, now) in (state or {}).get("changes", {}).items():
        print(f"resuming {run_dir} with {key} {then!r} -> {now!r}", file=sys.stderr)
    (run_dir / RESULT).unlink(missing_ok=True)  # a resumed run is unfinished until it ends again

    setup = build(config)
    env, eval_env, learners = setup.env, setup.eval_env, setup.learners
    frames = updates = 0
    elapsed_before = 0.0  # wall clock of earlier sittings: a resumed run reports its whole time
    eval_s = 0.0  # of which greedy evaluation, all sittings: return per training second reads both
    if state is not None:
        load_learned(setup, state, checkpoint_path)
        for learner in learners:
            learner.load_state_dict(state["learners"][learner.name])
        frames, updates = state["frames"], state["updates"]
        elapsed_before = state.get("wall_clock_s", 0.0)
        eval_s = state.get("eval_s", 0.0)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
    logger = MetricsLogger(run_dir, asdict(config), config.wandb, config.wandb_project)
    if resume:
        logger.truncate(frames)
    else:  # rows of an attempt killed before its first checkpoint: this run starts over
        logger.reset()

    eval_seed = config.seed + EVAL_SEED_OFFSET

    def greedy_eval() -> dict[str, float]:
        nonlocal eval_s
        tick = time.perf_counter()
        returns = evaluate(eval_env, setup.policy, spec.episode_length, eval_seed, setup.reward_key, setup.id_key)
        eval_s += time.perf_counter() - tick
        return returns

    started, start_frames = time.perf_counter(), frames

    def wall_clock_s() -> float:
        return elapsed_before + time.perf_counter() - started

    def out_of_time() -> bool:
        return config.time_limit_s is not None and wall_clock_s() - eval_s >= config.time_limit_s

    def follow_schedules() -> dict[str, float]:  # before the next batch is collected
        return {k: v for learner in learners if learner.schedule for k, v in learner.schedule(frames).items()}

    follow_schedules()
    last_eval: dict[str, float] = {}
    if frames == 0:
        warm = {k: v for learner in learners for k, v in learner.warm_start().items()}
        last_eval = greedy_eval()
        logger.log(0, {**warm, **last_eval})
    bar = tqdm(total=config.total_frames, initial=frames, unit="frame", disable=not config.progress,
               desc=f"{config.variant} on {spec.name}")
    try:
        # a run collects one batch at least, so that it ends on a checkpoint and an evaluation
        # even when its warm start alone spent the time limit (an inference network's can)
        while frames < config.total_frames and (frames == 0 or not out_of_time()):
            segment = frames // config.checkpoint_every
            segment_frames = min(config.checkpoint_every, config.total_frames - frames)
            torch.set_num_threads(config.threads)  # closing a batched env may have changed it
            torch.manual_seed(segment_seed(config.seed, segment))
            reseed(env, segment_seed(config.seed, segment))
            # An endless collector, stopped by hand: one that reaches its total_frames closes the env,
            # and closing a SerialEnv resets torch's thread count behind our back.
            collector = Collector(
                env, setup.policy, frames_per_batch=config.frames_per_batch, total_frames=-1,
                init_random_frames=max(0, config.warmup_frames - frames),
            )
            segment_end = frames + segment_frames
            for batch in collector:
                for learner in learners:
                    learner.store(batch)
                frames += batch.numel()
                tick = time.perf_counter()
                metrics = {"train/reward": batch["next", setup.reward_key].mean().item(), **follow_schedules()}
                for learner in learners:
                    metrics.update(learner.observe(batch))
                due = [learner for learner in learners if learner.ready(frames)]
                if due and due[0] is setup.learner:  # auxiliaries train beside the policy, not before it
                    metrics.update(update_learners(due, updates, config.updates_per_batch))
                    updates += config.updates_per_batch
                    metrics["timers/updates_per_second"] = config.updates_per_batch / (time.perf_counter() - tick)
                metrics["timers/frames_per_second"] = (frames - start_frames) / (time.perf_counter() - started)
                stopping = out_of_time()  # and evaluated now, so that the run ends on its return
                if stopping or frames // config.eval_every > (frames - batch.numel()) // config.eval_every:
                    last_eval = greedy_eval()
                    metrics.update(last_eval)
                # the run's wall clock so far (every sitting) and its evaluations' share: a return
                # curve against wall clock compares schedules (docs/performance.md)
                metrics["timers/wall_clock_s"] = wall_clock_s()
                metrics["timers/eval_s"] = eval_s
                logger.log(frames, metrics)
                bar.update(batch.numel())
                bar.set_postfix(eval_return=f"{last_eval.get('eval/return_mean', math.nan):.2f}", updates=updates)
                if frames >= segment_end or stopping:
                    break
            collector.shutdown(close_env=False)
            save_checkpoint(checkpoint_path, {
                "identity": identity, "frames": frames, "updates": updates,
                "wall_clock_s": wall_clock_s(), "eval_s": eval_s,
                "learners": {learner.name: learner.state_dict() for learner in learners},
            })
    finally:
        bar.close()
        logger.close()
        env.close(raise_if_closed=False)
    if not last_eval:  # a run resumed after its last batch
        last_eval = greedy_eval()
    eval_env.close(raise_if_closed=False)
    torch.set_num_threads(config.threads)  # closing a SerialEnv resets torch's thread count
    return _finish(TrainResult(run_dir, frames, updates, last_eval, wall_clock_s(), eval_s))

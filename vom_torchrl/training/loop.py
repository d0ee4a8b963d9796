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
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Transform
from tqdm import tqdm

from vom_torchrl.envs.make_env import learner_env, reseed
from vom_torchrl.envs.seeding import segment_seed
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.io import atomic_write_text, folder_lock, read_manifest, remove_stale_temp_files
from vom_torchrl.keys import OPPONENT_ID, REWARD
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.provenance import code_version, cpu_kernels
from vom_torchrl.training.checkpoint import RESUMABLE_KEYS, load_checkpoint, run_identity, save_checkpoint
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.evaluate import evaluate
from vom_torchrl.training.learner import Learner, first_non_finite, mean_outputs
from vom_torchrl.training.logger import MetricsLogger, read_metrics
from vom_torchrl.training.policy_learners import POLICY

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
    task_name: str  # for the progress bar
    episode_length: int  # of the evaluation episodes
    pool: OpponentPool | None = None  # what the learner plays (a checkpoint names it by digest); None: a team
    reward_key: NestedKey = REWARD
    id_key: NestedKey | None = OPPONENT_ID
    # what the variant adds to an env, with the networks this setup trains: another env (other
    # opponents, other seeds) the trained agent is played in needs them too (``vom eval``)
    env_transforms: Callable[[], list[Transform]] = list

    @property
    def learner(self) -> Learner:
        """The policy's learner."""
        return self.learners[0]


def make_eval_env(config: TrainConfig, pool: OpponentPool) -> EnvBase:
    """``eval_episodes`` sub-environments with the pool's members spread evenly over them."""
    return learner_env(pool.task, config.backend, config.eval_episodes, pool, config.seed, torch.device(config.device),
                       opponent_id=[i % len(pool) for i in range(config.eval_episodes)], switch_prob=config.switch_prob)


def run_dir_of(config: TrainConfig) -> Path:
    """``config.run_dir``, or ``runs/TASK-VARIANT-BACKEND-sSEED`` when it is not set."""
    return (Path(config.run_dir) if config.run_dir
            else Path("runs") / f"{config.task}-{config.variant}-{config.backend}-s{config.seed}")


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
        stacked = TensorDict.stack(outputs[learner.name])  # one stack serves the check and the means
        bad = first_non_finite(stacked, [index for index in indices if learner.due(index)])
        if bad is not None:
            raise VomError(f"non-finite {bad[0]} of the {learner.name} learner ({bad[2]}) at update {bad[1]}; "
                           "the last good checkpoint is kept")
        metrics.update(mean_outputs(stacked, "train" if learner.name == POLICY else learner.name))
    return metrics


def finish_run(result: TrainResult) -> TrainResult:
    """Mark a run finished: ``result.json`` appears only once its last evaluation is in."""
    summary = {"frames": result.frames, "updates": result.updates, "wall_clock_s": result.wall_clock_s,
               "eval_s": result.eval_s, "final_eval": result.final_eval, "code": code_version(),
               "kernels": cpu_kernels()}
    atomic_write_text(result.run_dir / RESULT, json.dumps(summary, indent=2) + "\n")
    return result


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


@dataclass
class Progress:
    """Where a run stands: counters that a checkpoint keeps, and this sitting's clock."""

    frames: int = 0
    updates: int = 0
    elapsed_before: float = 0.0  # wall clock of earlier sittings: a resumed run reports its whole time
    eval_s: float = 0.0  # of which greedy evaluation, all sittings: return per training second reads both
    last_eval: dict[str, float] = field(default_factory=dict)
    started: float = field(default_factory=lambda: time.perf_counter())  # read late: tests replace the clock
    start_frames: int = 0

    def wall_clock_s(self) -> float:
        return self.elapsed_before + time.perf_counter() - self.started

    def out_of_time(self, config: TrainConfig) -> bool:
        return config.time_limit_s is not None and self.wall_clock_s() - self.eval_s >= config.time_limit_s


def _run(config: TrainConfig, run_dir: Path, build: Callable[[TrainConfig], Setup], resume: bool) -> TrainResult:
    checkpoint_path = run_dir / CHECKPOINT
    setup = build(config)
    identity = run_identity(config, setup.pool)
    state = _resume_state(checkpoint_path, identity, resume)
    progress = _restore_progress(setup, state, checkpoint_path)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
    logger = MetricsLogger(run_dir, asdict(config), config.wandb, config.wandb_project)
    if resume:
        logger.truncate(progress.frames)
    else:  # rows of an attempt killed before its first checkpoint: this run starts over
        logger.reset()
    _follow_schedules(setup.learners, progress.frames)
    if progress.frames == 0:
        warm = {k: v for learner in setup.learners for k, v in learner.warm_start().items()}
        logger.log_metrics({**warm, **_evaluate(config, setup, progress)}, step=0)
    bar = tqdm(total=config.total_frames, initial=progress.frames, unit="frame", disable=not config.progress,
               desc=f"{config.variant} on {setup.task_name}")
    try:
        # a run collects one batch at least, so that it ends on a checkpoint and an evaluation
        # even when its warm start alone spent the time limit (an inference network's can)
        while progress.frames < config.total_frames and (progress.frames == 0 or not progress.out_of_time(config)):
            _train_segment(config, setup, progress, logger, bar)
            save_checkpoint(checkpoint_path, {
                "identity": identity, "frames": progress.frames, "updates": progress.updates,
                "wall_clock_s": progress.wall_clock_s(), "eval_s": progress.eval_s,
                "learners": {learner.name: learner.state_dict() for learner in setup.learners},
            })
    finally:
        bar.close()
        logger.close()
        setup.env.close(raise_if_closed=False)
    if not progress.last_eval:  # a run resumed after its last batch
        _evaluate(config, setup, progress)
    setup.eval_env.close(raise_if_closed=False)
    torch.set_num_threads(config.threads)  # closing a SerialEnv resets torch's thread count
    return finish_run(TrainResult(run_dir, progress.frames, progress.updates, progress.last_eval,
                                  progress.wall_clock_s(), progress.eval_s))


def _resume_state(checkpoint_path: Path, identity: dict, resume: bool) -> dict | None:
    """The checkpoint to go on from (None for a fresh run), checked before anything is rewritten."""
    run_dir = checkpoint_path.parent
    if checkpoint_path.exists() and not resume:
        raise VomError(f"{run_dir} already holds a run: pass --resume to continue it, or choose another run_dir")
    state = load_checkpoint(checkpoint_path, identity, RESUMABLE_KEYS) if resume else None
    if state is not None:
        check_metrics_reach(run_dir / "metrics.csv", state["frames"])
        for key, (then, now) in state.get("changes", {}).items():
            print(f"resuming {run_dir} with {key} {then!r} -> {now!r}", file=sys.stderr)
    (run_dir / RESULT).unlink(missing_ok=True)  # a resumed run is unfinished until it ends again
    return state


def _restore_progress(setup: Setup, state: dict | None, checkpoint_path: Path) -> Progress:
    """The learners' weights, optimisers and replays from ``state``, and the counters it kept."""
    if state is None:
        return Progress()
    load_learned(setup, state, checkpoint_path)
    for learner in setup.learners:
        learner.load_state_dict(state["learners"][learner.name])
    return Progress(state["frames"], state["updates"], state.get("wall_clock_s", 0.0), state.get("eval_s", 0.0),
                    start_frames=state["frames"])


def _follow_schedules(learners: list[Learner], frames: int) -> dict[str, float]:
    """Every learner's schedules set for ``frames`` (before the next batch is collected)."""
    return {k: v for learner in learners if learner.schedule for k, v in learner.schedule(frames).items()}


def _evaluate(config: TrainConfig, setup: Setup, progress: Progress) -> dict[str, float]:
    """Greedy returns on the evaluation episodes, timed into ``progress.eval_s``."""
    tick = time.perf_counter()
    progress.last_eval = evaluate(setup.eval_env, setup.policy, setup.episode_length,
                                  config.seed + EVAL_SEED_OFFSET, setup.reward_key, setup.id_key)
    progress.eval_s += time.perf_counter() - tick
    return progress.last_eval


def _train_segment(config: TrainConfig, setup: Setup, progress: Progress, logger: MetricsLogger, bar: tqdm) -> None:
    """One checkpoint's worth of frames (or fewer, at the time limit), from a reseeded start."""
    segment = progress.frames // config.checkpoint_every
    segment_end = progress.frames + min(config.checkpoint_every, config.total_frames - progress.frames)
    torch.set_num_threads(config.threads)  # closing a batched env may have changed it
    torch.manual_seed(segment_seed(config.seed, segment))
    reseed(setup.env, segment_seed(config.seed, segment))
    # An endless collector, stopped by hand: one that reaches its total_frames closes the env,
    # and closing a SerialEnv resets torch's thread count behind our back.
    collector = Collector(setup.env, setup.policy, frames_per_batch=config.frames_per_batch, total_frames=-1,
                          init_random_frames=max(0, config.warmup_frames - progress.frames))
    for batch in collector:
        stopping = _step(config, setup, progress, batch, logger)
        bar.update(batch.numel())
        bar.set_postfix(eval_return=f"{progress.last_eval.get('eval/return_mean', math.nan):.2f}",
                        updates=progress.updates)
        if progress.frames >= segment_end or stopping:
            break
    collector.shutdown(close_env=False)


def _step(config: TrainConfig, setup: Setup, progress: Progress, batch, logger: MetricsLogger) -> bool:
    """One collected batch: stored, learned from, evaluated when due, logged; whether the run's
    time is up (it is then evaluated now, so that it ends on its return)."""
    for learner in setup.learners:
        learner.store(batch)
    progress.frames += batch.numel()
    tick = time.perf_counter()
    metrics = {"train/reward": batch["next", setup.reward_key].mean().item(),
               **_follow_schedules(setup.learners, progress.frames)}
    for learner in setup.learners:
        metrics.update(learner.observe(batch))
    due = [learner for learner in setup.learners if learner.ready(progress.frames)]
    if due and due[0] is setup.learner:  # auxiliaries train beside the policy, not before it
        metrics.update(update_learners(due, progress.updates, config.updates_per_batch))
        progress.updates += config.updates_per_batch
        metrics["timers/updates_per_second"] = config.updates_per_batch / (time.perf_counter() - tick)
    metrics["timers/frames_per_second"] = (progress.frames - progress.start_frames) / (
        time.perf_counter() - progress.started)
    stopping = progress.out_of_time(config)
    if stopping or progress.frames // config.eval_every > (progress.frames - batch.numel()) // config.eval_every:
        metrics.update(_evaluate(config, setup, progress))
    # the run's wall clock so far (every sitting) and its evaluations' share: a return curve
    # against wall clock compares schedules (docs/performance.md)
    metrics["timers/wall_clock_s"] = progress.wall_clock_s()
    metrics["timers/eval_s"] = progress.eval_s
    logger.log_metrics(metrics, step=progress.frames)
    return stopping

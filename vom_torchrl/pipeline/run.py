"""``vom run TASK``: pool -> dataset -> opponent models -> variants -> evaluation -> report.

Everything lands in one run folder::

    runs/TASK/
      pipeline.yaml                 the resolved config (what ``vom run`` was asked to do)
      dataset.{safetensors,json}    the opponents' trajectories, with the held-out split
      models/{vae,grover}.*         the embedding networks (+ training history)
      arms/ARM-sSEED/               one training run each: metrics.csv, checkpoint.pt, result.json
      figures/*.png                 return curves, PCA of embeddings
      results.json, report.md       the tables and figures side by side

Each stage reuses what a previous call left, so running the same command again after a kill
resumes where it stopped (training runs from their last checkpoint).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vom_torchrl.config import check_values, import_modules
from vom_torchrl.envs.make_env import resolve_pool
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.io import atomic_write_text, check_plain_name, folder_lock
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.pipeline.config import ARMS, PipelineConfig
from vom_torchrl.pipeline.report import PipelineResults, write_report
from vom_torchrl.pipeline.stages import (
    Job, arms_stage, dataset_settings, dataset_stage, identification_stage, iicr_against_agent_stage, model_name,
    model_settings, model_stage, refuse_changed_run, refuse_changed_stages, timed,
)
from vom_torchrl.tasks import get_task
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.loop import check_config
from vom_torchrl.training.variants import get_variant


def arm_config(config: PipelineConfig, arm: str) -> TrainConfig:
    """``config.train`` changed by the arm's keys (from ``define_arms``, else :data:`ARMS`)."""
    definitions = {**ARMS, **config.define_arms}
    if arm not in definitions:
        raise VomError(f"unknown arm {arm!r}; known arms: {', '.join(definitions)} (add one under define_arms)")
    check_plain_name(arm, "arm name")  # it names the arm's run folders, arms/ARM-sSEED
    try:
        merged = OmegaConf.merge(OmegaConf.structured(config.train), definitions[arm])
    except OmegaConfBaseException as err:
        raise VomError(f"arm {arm!r}: {first_line(err)}") from None
    train = OmegaConf.to_object(merged)
    try:
        check_values(train, "train.")
    except VomError as err:
        raise VomError(f"arm {arm!r}: {err}") from None
    return train  # type: ignore[return-value]


def plan(config: PipelineConfig, out: Path) -> list[Job]:
    """Every arm x seed as a training config; refuses a bad arm before anything runs."""
    spec = get_task(config.task)
    jobs = []
    for arm in config.arms:
        base = arm_config(config, arm)
        variant = get_variant(base)  # a bad variant or bad settings stop here
        kind = variant.model_kind
        for seed in config.seeds:
            name = model_name(kind, seed if config.opponent_model_per_seed else None) if kind else None
            model = str(out / "models" / f"{name}.safetensors") if name else None
            train = replace(base, task=spec.name, pool=config.pool_name(), seed=seed, opponent_model=model,
                            imports=list(config.imports), threads=1, progress=False,
                            run_dir=str(out / "arms" / f"{arm}-s{seed}"))
            check_config(train)
            refuse_changed_run(train)
            jobs.append(Job(arm, seed, train, variant))
    return jobs


def run_pipeline(config: PipelineConfig) -> Path:
    """Run (or resume) the whole pipeline; returns the path of ``report.md``."""
    import_modules(config.imports)  # here for the plan's checks; every worker imports them again
    spec = get_task(config.task)
    out = Path(config.out) if config.out else Path("runs") / spec.name
    if not config.seeds or not config.arms:
        raise VomError("vom run needs at least one seed and one arm")
    for name, values in (("seeds", config.seeds), ("arms", config.arms)):
        repeated = sorted({str(v) for v in values if list(values).count(v) > 1})
        if repeated:
            raise VomError(f"{name} lists {', '.join(repeated)} more than once: two runs would write one folder")
    if config.jobs < 1:
        raise VomError(f"jobs must be at least 1, got {config.jobs}")
    jobs = plan(config, out)
    if any(j.arm == config.iicr_arm and j.variant.model_kind != "vae" for j in jobs):
        raise VomError(f"iicr_arm {config.iicr_arm!r} plays without the VAE embedding; name an arm of variant tom "
                       "or inference")
    pool = resolve_pool(spec, config.pool_name())
    if config.iicr_episodes < 2 * len(pool):
        raise VomError(f"iicr_episodes must give every opponent at least two episodes, got {config.iicr_episodes}")
    for job in jobs:  # a variant that cannot run on this pool stops here, not in a worker
        job.variant.check(job.config)
        if job.config.opponent_model is None and job.variant.learns:
            job.variant.context(pool, job.config)
    with folder_lock(out, "pipeline folder"), _sigterm_as_interrupt():
        return _run_stages(config, out, jobs, pool)


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops the pipeline as Ctrl-C does: the workers are stopped, their checkpoints kept."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run_stages(config: PipelineConfig, out: Path, jobs: list[Job], pool: OpponentPool) -> Path:
    """Every stage, in order, with the pipeline folder's lock held by the caller."""
    backend = config.train.backend
    needed = sorted({(j.variant.model_kind, j.seed if config.opponent_model_per_seed else None)
                     for j in jobs if j.variant.model_kind}, key=str)
    model_configs = {model_name(kind, seed): replace(
        config.opponent_model, kind=kind, seed=config.opponent_model.seed if seed is None else seed)
        for kind, seed in needed}
    refuse_changed_stages(out, dataset_settings(pool, backend, config.dataset_episodes, config.held_out_fraction),
                          {name: model_settings(c) for name, c in model_configs.items()})
    atomic_write_text(out / "pipeline.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
    torch.set_num_threads(max(1, config.jobs))
    stages: dict[str, float] = {}

    dataset = timed(stages, "dataset", lambda: dataset_stage(
        out, pool, backend, config.dataset_episodes, config.held_out_fraction))
    models = {name: timed(stages, f"opponent model ({c.kind})", lambda name=name, c=c: model_stage(
        out, dataset, c, config.progress, name)) for name, c in model_configs.items()}
    longest_first = sorted(jobs, key=lambda j: -j.variant.relative_cost)  # no worker idles at the end
    runs = timed(stages, "variants", lambda: arms_stage(longest_first, config.jobs, config.progress))
    inference_runs = {j.name: Path(j.config.run_dir) for j in jobs if j.variant.identifies}
    identified = timed(stages, "identification", lambda: identification_stage(
        inference_runs, config.identification_episodes, len(pool), config.progress))
    against = {j.name: Path(j.config.run_dir) for j in jobs if j.arm == config.iicr_arm}
    against_agent = timed(stages, "IICR against the agents", lambda: iicr_against_agent_stage(
        against, config.iicr_episodes, config.progress))
    results = PipelineResults(config, out, pool, dataset, models, jobs, runs, identified, against_agent, stages)
    return timed(stages, "report", lambda: write_report(results))

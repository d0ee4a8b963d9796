"""``vom run TASK``: pool -> dataset -> opponent models -> variants -> evaluation -> report.

Everything lands in one run folder::

    runs/TASK/
      pipeline.yaml                 the resolved config (what ``vom run`` was asked to do)
      provenance.json               every call's command and git commit
      dataset.{safetensors,json}    the opponents' trajectories, with the held-out split
      models/{vae,grover}.*         the embedding networks (+ training history)
      arms/ARM-sSEED/               one training run each: metrics.csv, checkpoint.pt, result.json
      figures/*.png                 return curves, PCA of embeddings
      results.json, report.md       the tables and figures side by side

Each stage reuses what a previous call left, so running the same command again after a kill
resumes where it stopped (training runs from their last checkpoint).
"""

from __future__ import annotations

import json
import re
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vom_torchrl.config import check_values, import_modules
from vom_torchrl.data.opponent_dataset import check_dataset_split
from vom_torchrl.envs.make_env import resolve_pool
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.eval.config import EvalConfig
from vom_torchrl.eval.run import eval_job
from vom_torchrl.io import atomic_write_text, check_plain_name, folder_lock, read_manifest, require_keys
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.pipeline.config import ARMS, PipelineConfig
from vom_torchrl.pipeline.executors import executor_settings, make_executor
from vom_torchrl.pipeline.report import PipelineResults, write_report
from vom_torchrl.pipeline.stages import (
    DATASET,
    Job,
    dataset_job,
    dataset_settings,
    dataset_stage,
    identify,
    iicr_against_agent,
    model_job,
    model_name,
    model_settings,
    model_stage,
    refuse_changed_run,
    refuse_changed_stages,
    train_job,
)
from vom_torchrl.pipeline.steps import GraphResult, Step, StepFailed, timed
from vom_torchrl.provenance import code_version, cpu_kernels, invoked_command
from vom_torchrl.tasks import TaskSpec, get_task
from vom_torchrl.train.run import check_config
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.variants import get_variant

PROVENANCE = "provenance.json"


def arm_config(config: PipelineConfig, arm: str) -> TrainConfig:
    """``config.train`` changed by the arm's keys (from ``define_arms``, else ``recipes/arms.yaml``)."""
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


def plan(config: PipelineConfig, spec: TaskSpec, out: Path, pool_name: str) -> list[Job]:
    """Every arm x seed as a training config on ``spec`` against ``pool_name``; refuses a bad arm
    before anything runs."""
    jobs = []
    for arm in config.arms:
        base = arm_config(config, arm)
        variant = get_variant(base)  # a bad variant or bad settings stop here
        kind = variant.model_kind
        for seed in config.seeds:
            name = model_name(kind, seed if config.opponent_model_per_seed else None) if kind else None
            model = str(out / "models" / f"{name}.safetensors") if name else None
            train = replace(base, task=spec.name, pool=pool_name, seed=seed, opponent_model=model,
                            imports=list(config.imports), threads=1, progress=False,
                            run_dir=str(out / "arms" / f"{arm}-s{seed}"))
            check_config(train)
            refuse_changed_run(train)
            jobs.append(Job(arm, seed, train, variant, name))
    return jobs


def run_pipeline(config: PipelineConfig) -> Path:
    """Run (or resume) the whole pipeline on ``config.executor``; returns the path of ``report.md``."""
    pipeline = prepare(config)
    executor = make_executor(executor_settings(config, pipeline.out))
    with folder_lock(pipeline.out, "pipeline folder"), _sigterm_as_interrupt():
        pipeline.start()
        result = executor.run(pipeline.steps(), list(config.imports))
        return pipeline.finish(result)


def prepare(config: PipelineConfig) -> Pipeline:
    """Every check of the pipeline, before anything is written: bad arms, variants that cannot run
    on the pool, stages 1-2 or runs in the folder made with other settings."""
    import_modules(config.imports)  # here for the plan's checks; every worker imports them again
    spec = get_task(config.task)
    out = run_folder(config, spec)
    if not config.seeds or not config.arms:
        raise VomError("vom run needs at least one seed and one arm")
    for name, values in (("seeds", config.seeds), ("arms", config.arms)):
        repeated = sorted({str(v) for v in values if list(values).count(v) > 1})
        if repeated:
            raise VomError(f"{name} lists {', '.join(repeated)} more than once: two runs would write one folder")
    if config.jobs < 1:
        raise VomError(f"jobs must be at least 1, got {config.jobs}")
    pool_name, eval_pools = config.split(len(resolve_pool(spec, config.pool_name())))
    jobs = plan(config, spec, out, pool_name)
    if any(j.arm == config.iicr_arm and j.variant.model_kind != "vae" for j in jobs):
        raise VomError(f"iicr_arm {config.iicr_arm!r} plays without the VAE embedding; name an arm of variant tom "
                       "or inference")
    pool = resolve_pool(spec, pool_name)
    evaluated = {name: (name, resolve_pool(spec, name), 0.0) for name in eval_pools}  # a bad pool stops here
    evaluated.update({label: (name, pool, p) for label, (name, p) in config.switching(pool_name).items()})
    if config.iicr_episodes < 2 * len(pool):
        raise VomError(f"iicr_episodes must give every opponent at least two episodes, got {config.iicr_episodes}")
    for job in jobs:  # a variant that cannot run on this pool stops here, not in a worker
        job.variant.check(job.config)
        if job.config.opponent_model is None and job.variant.learns:
            job.variant.context(pool, job.config)
    needed = sorted({(j.variant.model_kind, j.seed if config.opponent_model_per_seed else None)
                     for j in jobs if j.variant.model_kind}, key=str)
    if needed:
        check_dataset_split(config.dataset_episodes, config.held_out_fraction)
    models = {model_name(kind, seed): replace(
        config.opponent_model, kind=kind, seed=config.opponent_model.seed if seed is None else seed)
        for kind, seed in needed}
    pipeline = Pipeline(config, out, jobs, pool, models, evaluated)
    refuse_changed_stages(out, pipeline.dataset_settings(), {name: model_settings(c) for name, c in models.items()})
    return pipeline


def pool_folder(name: str) -> str:
    """A folder name for an eval pool's games: its name, a path's or a selection's separators as dashes."""
    return re.sub(r"[^A-Za-z0-9_.,-]+", "-", name).strip(".-") or "pool"


def record_invocation(out: Path) -> None:
    """Append this call's command and code to ``provenance.json``: a folder resumed by other code
    says so, and the results tables (``vom results``) read the commit from each run."""
    path = out / PROVENANCE
    calls = []
    if path.exists():
        record = read_manifest(path, "provenance record")
        require_keys(record, ("calls",), "provenance record", path)
        calls = list(record["calls"])
    calls.append({"command": invoked_command(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **code_version(),
                  "kernels": cpu_kernels()})
    atomic_write_text(path, json.dumps({"calls": calls}, indent=2) + "\n")


def run_folder(config: PipelineConfig, spec: TaskSpec) -> Path:
    return Path(config.out) if config.out else Path("runs") / spec.name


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


@dataclass
class Pipeline:
    """A checked pipeline (:func:`prepare`): its graph of steps, and the report made of their outcomes."""

    config: PipelineConfig
    out: Path
    jobs: list[Job]
    pool: OpponentPool
    models: dict[str, OpponentModelConfig]  # model name -> its config
    # stage 5: a game's label -> the pool every arm plays after training (its name, the pool) and
    # the probability that the playing member is redrawn at each step
    eval_pools: dict[str, tuple[str, OpponentPool, float]]

    def evaluations(self) -> list[tuple[str, Job, EvalConfig, str]]:
        """Stage 5's games: (label, job, its ``vom eval`` config, the file it writes) for every arm
        that can play the game's pool (another pool, or its own with switching members).
        ``oracle_id`` reads its own pool's member ids, so it plays only pools of that size."""
        games = []
        for label, (name, pool, switch_prob) in self.eval_pools.items():
            for job in self.jobs:
                if job.config.variant == "oracle_id" and len(pool) != len(self.pool):
                    continue
                out = self.out / "eval_pools" / pool_folder(label) / f"{job.name}.json"
                games.append((label, job, EvalConfig(run_dir=job.run_dir, pool=name, switch_prob=switch_prob,
                                                     episodes=self.config.eval_pool_episodes, out=str(out)), str(out)))
        return games

    def dataset_settings(self) -> dict:
        return dataset_settings(self.pool, self.config.train.backend, self.config.dataset_episodes,
                                self.config.held_out_fraction)

    def start(self) -> None:
        """Write the resolved config (the folder's lock held): what this folder was asked to do."""
        atomic_write_text(self.out / "pipeline.yaml", OmegaConf.to_yaml(OmegaConf.structured(self.config)))
        record_invocation(self.out)

    def key(self, *parts: str) -> str:
        return str(self.out.joinpath(*parts))

    def steps(self) -> list[Step]:
        """Dataset -> embedding networks -> arms (those without an embedding start at once) ->
        identification and IICR of the trained agents; each step names the ones it needs."""
        config, logs = self.config, self.out / "logs"
        dataset = Step(self.key(DATASET), "dataset", dataset_job, (
            self.out, self.pool, config.train.backend, config.dataset_episodes, config.held_out_fraction),
            log=str(logs / "dataset.log"))
        models = [Step(self.key("models", name), f"opponent model ({c.kind})", model_job,
                       (self.out, self.pool.task, self.pool.name, c, name), needs=(dataset.key,),
                       log=str(logs / f"model-{name}.log")) for name, c in self.models.items()]
        longest_first = sorted(self.jobs, key=lambda j: -j.variant.relative_cost)  # no worker idles at the end
        arms = [Step(job.run_dir, "variants", train_job, (job.config,),
                     needs=(self.key("models", job.model),) if job.model else (),
                     log=str(logs / f"{job.name}.log"), frames=job.config.total_frames, run_dir=job.run_dir)
                for job in longest_first]
        identify_steps = [Step(self.key("identification", job.name), "identification", identify, (
            Path(job.run_dir), config.identification_episodes, len(self.pool)), needs=(job.run_dir,),
            log=str(logs / f"identification-{job.name}.log")) for job in self.jobs if job.variant.identifies]
        iicr_steps = [Step(self.key("iicr", job.name), "IICR against the agents", iicr_against_agent, (
            Path(job.run_dir), config.iicr_episodes), needs=(job.run_dir,),
            log=str(logs / f"iicr-{job.name}.log")) for job in self.jobs if job.arm == config.iicr_arm]
        evaluations = [Step(out, "against other pools", eval_job, (c,), needs=(job.run_dir,),
                            log=str(logs / f"eval-{Path(out).parent.name}-{job.name}.log"))
                       for _, job, c, out in self.evaluations()]
        return [dataset, *models, *arms, *identify_steps, *iicr_steps, *evaluations]

    def finish(self, result: GraphResult) -> Path:
        """The report, from the steps' outcomes and the files they left; refused if a step failed."""
        steps = self.steps()
        failed = [result.outcomes[s.key] for s in steps if not result.outcomes[s.key].ok]
        if failed:
            raise StepFailed(failed)
        stages = result.stage_seconds(steps)
        dataset = timed(stages, "reading back", lambda: dataset_stage(
            self.out, self.pool, self.config.train.backend, self.config.dataset_episodes,
            self.config.held_out_fraction))
        models = {name: model_stage(self.out, dataset, c, name) for name, c in self.models.items()}
        runs = {j.name: result.value(j.run_dir) for j in self.jobs}
        identified = {j.name: result.value(self.key("identification", j.name))
                      for j in self.jobs if j.variant.identifies}
        against = {j.name: result.value(self.key("iicr", j.name)) for j in self.jobs if j.arm == self.config.iicr_arm}
        evaluated: dict[str, dict[str, dict]] = {name: {} for name in self.eval_pools}
        for name, job, _, out in self.evaluations():
            evaluated[name][job.name] = result.value(out)
        results = PipelineResults(self.config, self.out, self.pool, dataset, models, self.jobs, runs, identified,
                                  against, stages, evaluated)
        return timed(stages, "report", lambda: write_report(results))

"""``executor: ray``: the sweep as one Ray Tune experiment. Each trial is a Tune trainable that
runs its point's pipeline (:func:`~vom_torchrl.sweep.trial_job.run_prepared`) and reports the
objective arm's greedy return at every evaluation, so that a scheduler (ASHA, the median rule)
stops hopeless trials early. Trials start as resources free up, with no batch to wait for: a grid
is ``tune.grid_search`` over its pending points, a study Ray's ``OptunaSearch`` told every finished
trial. ``max_failures`` retries a failed trial, which resumes from its checkpoints.

Resuming is a rerun of ``vom sweep``: the trials' records and run folders are the single record,
so a rerun hands Tune only the trials that have not finished, and one cut off mid-run resumes from
its pipeline's checkpoints. Tune's own experiment state (``OUT/tune``) is never restored, since
``Tuner.restore`` unpickles it and loading here never runs code from a file.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import threading
from pathlib import Path
from typing import Any

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import require
from vom_torchrl.io import atomic_write_text, read_manifest
from vom_torchrl.pipeline.executors import executor_settings
from vom_torchrl.pipeline.executors.ray import RayExecutor, connect, quiet_logger
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.engines.base import SWEEP_ENGINES, SweepEngine
from vom_torchrl.sweep.records import is_finished, read_records, record_if_missing
from vom_torchrl.sweep.space import Label, Space, trial_id
from vom_torchrl.sweep.stages import make_shared_stages, owners_lock
from vom_torchrl.sweep.trial import objective_runs, prepare_trial, unfinished_row
from vom_torchrl.sweep.trial_job import run_prepared
from vom_torchrl.training.logger import metric_series

#: what every trial reports: the objective arm's greedy return (its mean over seeds)
METRIC = "eval_return"
#: the numbers a study's trials claimed, by trial id
NUMBERS = "tune_numbers.json"
#: how often a trial reads its runs' metrics for new evaluations
POLL_S = 5.0


def trial_point(space: Space, params: dict[str, Any], out: Path, offset: int) -> tuple[int, dict[str, Label]]:
    """A Tune trial's number and point: a grid's ``trial`` parameter indexes its points; a study's
    parameters are the point, numbered after the ``offset`` trials finished before this experiment
    in the order its trials claim a number (``OUT/tune_numbers.json``, so that a retried trial
    keeps its own)."""
    if "trial" in params:
        number = int(params["trial"])
        point = next(itertools.islice(space.grid(), number, None), None)
        if point is None:
            raise VomError(f"the sweep's grid has no point {number}")
        return number, point
    assignment = {name: params[name] for name in space.names}
    return claim_number(out, trial_id(assignment), offset), assignment


def claim_number(out: Path, key: str, offset: int) -> int:
    """Trial ``key``'s number: the one it claimed before, or the next after ``offset`` and every
    number claimed so far; claimed under a lock, since trials start side by side."""
    path = out / NUMBERS
    with owners_lock(out):
        numbers = read_manifest(path, "Tune trial numbers") if path.is_file() else {}
        if key not in numbers:
            numbers[key] = max([offset - 1, *numbers.values()]) + 1
            atomic_write_text(path, json.dumps(numbers, indent=2, sort_keys=True) + "\n")
        return int(numbers[key])


def tune_trial(params: dict[str, Any], sweep: SweepConfig, offset: int) -> None:
    """The trainable: the trial's pipeline in a thread, its evaluations reported as they appear,
    then its objective; a failed trial raises, for Tune to retry."""
    from ray import tune

    space = Space(sweep.space)
    number, assignment = trial_point(space, params, Path(sweep.out), offset)
    trial = prepare_trial(sweep, space, number, assignment)
    outcome: dict[str, Any] = {}

    def work() -> None:
        try:
            outcome["row"] = run_prepared(trial, sweep, space, sweep.resources_per_trial.cpu)
        except BaseException as err:  # handed to the trainable's thread, which raises it to Tune
            outcome["error"] = err

    worker = threading.Thread(target=work, name=f"trial-{number}", daemon=True)
    worker.start()
    runs, reported = objective_runs(trial, sweep), 0
    while worker.is_alive():
        worker.join(POLL_S)
        for frames, value in evaluations(runs)[reported:]:
            tune.report({METRIC: value, "frames": frames, "trial": number})
            reported += 1
    if "error" in outcome:
        raise outcome["error"]
    row = outcome["row"]
    if not is_finished(row):
        raise VomError(f"trial {number}: {row['error']}")
    tune.report({METRIC: float(row["objective"]) if row["status"] == "ok" else float("nan"), "trial": number,
                 "final": True})


def evaluations(runs: list[str]) -> list[tuple[int, float]]:
    """(frames, mean over the runs) of every evaluation all ``runs`` have logged so far."""
    series = []
    for run in runs:
        path = Path(run) / "metrics.csv"
        try:
            series.append(metric_series(path, "eval/return_mean") if path.is_file() else ([], []))
        except VomError:  # a line being written; read again at the next poll
            return []
    count = min((len(frames) for frames, _ in series), default=0)
    return [(series[0][0][i], sum(values[i] for _, values in series) / len(series)) for i in range(count)]


@SWEEP_ENGINES.register("ray")
class TuneEngine(SweepEngine):
    def check(self) -> None:
        require("ray", "ray", "executor 'ray'")
        require("ray.tune", "ray", "executor 'ray'")
        if self.config.method == "optuna":
            require("optuna", "sweep", "method optuna")
        if self.base.ray_address is None and "RAY_ADDRESS" not in os.environ:
            self._check_local_resources()

    def _check_local_resources(self) -> None:
        """A trial asking more than a Ray started here has would wait for ever: refused."""
        wanted = self.config.resources_per_trial
        if wanted.cpu > self.base.jobs:
            raise VomError(f"resources_per_trial.cpu={wanted.cpu} is more than the local Ray instance's "
                           f"{self.base.jobs} CPUs (jobs={self.base.jobs}): lower it, raise jobs, or give ray_address")
        if wanted.gpu > 0:
            import torch

            if wanted.gpu > torch.cuda.device_count():
                raise VomError(f"resources_per_trial.gpu={wanted.gpu:g} is more than this machine's "
                               f"{torch.cuda.device_count()} GPUs")

    #: the trial function Tune runs (a test swaps in a fake objective)
    trainable = staticmethod(tune_trial)

    def run(self, rows: dict[str, dict]) -> None:
        ray = require("ray", "ray", "executor 'ray'")
        settings = executor_settings(self.base, self.out)
        started_here = connect(ray, settings)
        try:
            self._fit(rows, RayExecutor(settings))
        finally:
            if started_here:
                ray.shutdown()

    def _fit(self, rows: dict[str, dict], stage_executor: RayExecutor) -> None:
        from ray import tune

        done = len(rows)
        mode = "max" if self.config.direction == "maximize" else "min"
        pending: list[tuple[int, dict[str, Label]]] = []
        if self.config.method == "grid":
            pending = list(self.pending_grid(rows))
            if not pending:
                return
            if self.config.share_stages:
                make_shared_stages([prepare_trial(self.config, self.space, n, a) for n, a in pending], self.out,
                                   stage_executor, list(self.base.imports))
            param_space: dict[str, Any] = {"trial": tune.grid_search([n for n, _ in pending])}
            samples, search = 1, None
        else:
            samples = (self.config.trials or 0) - done
            if samples <= 0:
                return
            param_space, search = {}, self._optuna_search(rows, mode)
        trainable = tune.with_resources(tune.with_parameters(self.trainable, sweep=self.config, offset=done),
                                        {"cpu": self.config.resources_per_trial.cpu,
                                         "gpu": self.config.resources_per_trial.gpu})
        # reuse_actors: a trial after the first in a worker pays no new process and no torch import;
        # Tune reuses a worker only once its last trial's thread has ended, else it starts a new one
        tuner = tune.Tuner(
            trainable, param_space=param_space,
            tune_config=tune.TuneConfig(metric=METRIC, mode=mode, num_samples=samples, search_alg=search,
                                        scheduler=self._scheduler(), reuse_actors=True,
                                        max_concurrent_trials=self.config.parallel_trials),
            run_config=tune.RunConfig(name="tune", storage_path=str(self.out.resolve()), verbose=0,
                                      failure_config=tune.FailureConfig(max_failures=self.config.max_failures)))
        with (self.out / "tune.log").open("a") as log, contextlib.redirect_stdout(log), quiet_logger("ray.tune"):
            results = tuner.fit()  # Tune's tables and notices go to OUT/tune.log, not over the driver's lines
        found = read_records(self.out, self.space.names)
        points = dict(pending)  # a grid trial's point by its number, without walking the grid for each
        for index in range(len(results)):
            result = results[index]
            metrics: dict[str, Any] = result.metrics or {}
            params = result.config or {}
            number, assignment = ((int(params["trial"]), points[int(params["trial"])]) if "trial" in params
                                  else trial_point(self.space, params, self.out, done))
            key = trial_id(assignment)
            if key not in found:  # Tune ended it before it wrote its record
                status = "failed" if result.error else "stopped"
                error = (f"ray tune: {first_line(result.error)}" if result.error else
                         f"stopped by {self.config.scheduler} after {metrics.get('training_iteration', 0)} "
                         f"evaluations, at {METRIC} {metrics.get(METRIC, float('nan')):.4g}")
                found[key] = unfinished_row(number, assignment, status, error,
                                            float(metrics.get("time_total_s", 0.0)))
                record_if_missing(self.out / "trials" / key, found[key])
            rows[key] = found[key]
        self.write(rows)

    def _optuna_search(self, rows: dict[str, dict], mode: str) -> Any:
        import optuna
        from ray.tune.search.optuna import OptunaSearch

        finished = [r for r in sorted(rows.values(), key=lambda r: int(r["trial"])) if r["status"] == "ok"]
        return OptunaSearch(space=self.space.optuna_distributions(), metric=METRIC, mode=mode,
                            sampler=optuna.samplers.TPESampler(seed=self.config.sampler_seed + len(rows)),
                            points_to_evaluate=[self.space.assignment_of(r) for r in finished] or None,
                            evaluated_rewards=[float(r["objective"]) for r in finished] or None)

    def _scheduler(self) -> Any:
        from ray.tune.schedulers import ASHAScheduler, FIFOScheduler, MedianStoppingRule

        evaluations = self.base.train.total_frames // self.base.train.eval_every + 2  # the final greedy one too
        if self.config.scheduler == "asha":
            return ASHAScheduler(time_attr="training_iteration", max_t=evaluations,
                                 grace_period=self.config.grace_period, reduction_factor=self.config.reduction_factor)
        if self.config.scheduler == "median":
            return MedianStoppingRule(time_attr="training_iteration", grace_period=self.config.grace_period,
                                      min_samples_required=3)
        return FIFOScheduler()

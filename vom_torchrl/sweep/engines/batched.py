"""Trials in batches of ``parallel_trials``, the jobs of a batch's trials one graph on the
pipeline's executor (``local`` or a user's), a row per trial as its batch ends. A batch waits for
its slowest trial: on one machine that costs little, and a batch's trials share their dataset and
embedding networks within the graph."""

from __future__ import annotations

from contextlib import ExitStack
from typing import Any, Literal, cast

from vom_torchrl.io import folder_lock
from vom_torchrl.pipeline.executors import Executor, executor_settings, make_executor
from vom_torchrl.pipeline.steps import Step
from vom_torchrl.sweep.engines.base import SWEEP_ENGINES, SweepEngine
from vom_torchrl.sweep.records import write_record
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.space import Label, Space, trial_id
from vom_torchrl.sweep.stages import read_owners, shared_steps, write_owners
from vom_torchrl.sweep.trial import prepare_trial, trial_row


@SWEEP_ENGINES.register("batched")
class BatchedEngine(SweepEngine):
    def check(self) -> None:
        self.executor: Executor = make_executor(executor_settings(self.base, self.out))

    def run(self, rows: dict[str, dict]) -> None:
        owners = read_owners(self.out)
        attempted: set[str] = set()  # a failed grid trial is retried once per run of the sweep, not in a loop
        while True:
            batch = self._next_batch(rows, attempted)
            if not batch:
                return
            trials = [prepare_trial(self.config, self.space, number, assignment) for number, assignment in batch]
            attempted.update(t.id for t in trials)
            steps: list[Step] = []
            for t in trials:
                steps.extend(shared_steps(t, owners, {s.key for s in steps}) if self.config.share_stages
                             else t.pipeline.steps())
            if self.config.share_stages:
                write_owners(self.out, owners)
            with ExitStack() as locks:
                for t in trials:
                    locks.enter_context(folder_lock(t.pipeline.out, "pipeline folder"))
                    t.pipeline.start()
                result = self.executor.run(steps, list(self.base.imports))
                for t in trials:
                    rows[t.id] = trial_row(t, result, self.config, self.space)
                    write_record(t.pipeline.out, rows[t.id])
            self.write(rows)

    def _next_batch(self, rows: dict[str, dict], attempted: set[str]) -> list[tuple[int, dict[str, Label]]]:
        if self.config.method == "grid":
            todo = []
            for number, assignment in self.pending_grid(rows):
                if trial_id(assignment) in attempted:
                    continue
                todo.append((number, assignment))
                if len(todo) == self.config.parallel_trials:
                    break
            return todo
        return ask_optuna(self.config, self.space, rows)


def ask_optuna(config: SweepConfig, space: Space, rows: dict[str, dict]) -> list[tuple[int, dict[str, Label]]]:
    """The next ``parallel_trials`` trials of the study, asked of a TPE sampler told every
    finished trial; seeded by the history's length, so the same history asks the same trials."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    done = sorted(rows.values(), key=lambda r: int(r["trial"]))
    left = (config.trials or 0) - len(done)
    if left <= 0:
        return []
    distributions = space.optuna_distributions()
    sampler = optuna.samplers.TPESampler(seed=config.sampler_seed + len(done))
    # SweepConfig checks it is one of the two (an OmegaConf structured config cannot hold a Literal)
    direction = cast(Literal["minimize", "maximize"], config.direction)
    study = optuna.create_study(direction=direction, sampler=sampler)
    for r in done:
        study.add_trial(optuna.trial.create_trial(params=space.assignment_of(r), distributions=distributions,
                                                  **told(r)))
    batch = []
    for i in range(min(left, config.parallel_trials)):
        asked = study.ask(distributions)
        batch.append((len(done) + i, dict(asked.params)))
    return batch


def told(row: dict[str, Any]) -> dict[str, Any]:
    """What Optuna is told of a finished row: its value, or that it failed or was pruned."""
    import optuna

    state = optuna.trial.TrialState
    if row["status"] == "ok":
        return {"state": state.COMPLETE, "value": float(row["objective"])}
    return {"state": state.PRUNED if row["status"] == "stopped" else state.FAIL, "value": None}

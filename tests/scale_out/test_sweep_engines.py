"""The sweep engines without a driver barrier: Ray Tune (Optuna, ASHA, retries) on a local Ray
instance, and SLURM (an Optuna study as journal-sharing workers, requeue) through submitit's local
executor. A grid on each, with the local numbers, is in test_sweep.py."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from tests.scale_out import sweep_trainables
from tests.scale_out.conftest import sweep_file, sweep_rows
from vom_torchrl.cli import main
from vom_torchrl.sweep.config import sweep_config
from vom_torchrl.sweep.engines.tune import TuneEngine
from vom_torchrl.sweep.run import run_sweep

pytestmark = pytest.mark.slow
#: the Ray Tune cases run on the worker of the package's one Ray cluster; the rest spread over the workers
ON_THE_RAY_WORKER = pytest.mark.xdist_group("ray")

RANGE = {"train.lr_actor": {"low": 1.0e-4, "high": 2.0e-3, "log": True}}


def _sweep_file(folder: Path, **keys) -> Path:
    return sweep_file(folder, **{"parallel_trials": 2, **keys})


# ---- Ray Tune -------------------------------------------------------------------------------------

@ON_THE_RAY_WORKER
def test_ray_tune_asha_stops_a_trial_bad_from_its_first_evaluations(ray_cluster: None, tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(TuneEngine, "trainable", staticmethod(sweep_trainables.last_trial_bad_early))
    path = _sweep_file(tmp_path, scheduler="asha", grace_period=1, reduction_factor=2, parallel_trials=1,
                       share_stages=False)
    run_sweep(sweep_config(path, ["executor=ray"]))
    rows = sweep_rows(tmp_path / "sweep")
    assert [r["status"] for r in rows] == ["ok", "ok", "ok", "stopped"]
    assert "stopped by asha after 1 evaluations" in rows[3]["error"]
    run_sweep(sweep_config(path, ["executor=ray"]))  # a stopped trial is not retried
    assert [r["status"] for r in sweep_rows(tmp_path / "sweep")] == ["ok", "ok", "ok", "stopped"]


@ON_THE_RAY_WORKER
def test_ray_tune_retries_a_failed_trial_max_failures_times(ray_cluster: None, tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(TuneEngine, "trainable", staticmethod(sweep_trainables.fails_once))
    path = _sweep_file(tmp_path, trials=1, share_stages=False)
    run_sweep(sweep_config(path, ["executor=ray"]))
    assert [r["status"] for r in sweep_rows(tmp_path / "sweep")] == ["failed"]
    for marker in (tmp_path / "sweep").glob("attempted-*"):
        marker.unlink()
    run_sweep(sweep_config(path, ["executor=ray", "max_failures=1"]))  # the failed trial again, retried once
    assert [r["status"] for r in sweep_rows(tmp_path / "sweep")] == ["ok"]


@ON_THE_RAY_WORKER
def test_ray_tune_optuna_finishes_its_study_and_a_rerun_tells_it_the_finished_trials(
        ray_cluster: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(TuneEngine, "trainable", staticmethod(sweep_trainables.quadratic))
    path = _sweep_file(tmp_path, method="optuna", trials=3, space=RANGE, parallel_trials=1)  # one reused actor
    run_sweep(sweep_config(path, ["executor=ray"]))
    rows = sweep_rows(tmp_path / "sweep")
    assert [r["trial"] for r in rows] == ["0", "1", "2"] and {r["status"] for r in rows} == {"ok"}
    assert all(1.0e-4 <= float(r["train.lr_actor"]) <= 2.0e-3 for r in rows)
    run_sweep(sweep_config(path, ["executor=ray", "trials=5"]))
    again = sweep_rows(tmp_path / "sweep")
    assert [r["trial"] for r in again] == ["0", "1", "2", "3", "4"] and again[:3] == rows


# ---- SLURM, through submitit's local executor ----------------------------------------------------------

def test_an_optuna_study_on_slurm_is_workers_sharing_one_journal(tmp_path: Path) -> None:
    import optuna

    path = _sweep_file(tmp_path, method="optuna", trials=3, space=RANGE)
    run_sweep(sweep_config(path, ["executor=slurm", "slurm.cluster=local"]))
    rows = sweep_rows(tmp_path / "sweep")
    assert [r["trial"] for r in rows] == ["0", "1", "2"] and {r["status"] for r in rows} == {"ok"}
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(tmp_path / "sweep" / "optuna.journal")))
    study = optuna.load_study(study_name="vom-sweep", storage=storage)
    told = {t.number: t.value for t in study.trials}
    assert told == {int(r["trial"]): pytest.approx(float(r["objective"]), rel=1e-5) for r in rows}


def test_two_drivers_given_one_journal_share_one_study(tmp_path: Path) -> None:
    """Two sweep folders, one journal: the second driver's study of three trials already holds the
    first driver's two, so its workers train the third alone (each folder records its own). The
    workers run in this process (submitit's ``debug`` cluster): what is shared is the journal, and
    workers in processes of their own are the test above."""
    journal = tmp_path / "shared" / "study.journal"
    first, second = tmp_path / "a", tmp_path / "b"
    first.mkdir()
    second.mkdir()
    run_sweep(sweep_config(_sweep_file(first, method="optuna", trials=2, space=RANGE, journal=str(journal)),
                           ["executor=slurm", "slurm.cluster=debug"]))
    run_sweep(sweep_config(_sweep_file(second, method="optuna", trials=3, space=RANGE, journal=str(journal)),
                           ["executor=slurm", "slurm.cluster=debug"]))
    assert [(r["trial"], r["status"]) for r in sweep_rows(first / "sweep")] == [("0", "ok"), ("1", "ok")]
    assert [(r["trial"], r["status"]) for r in sweep_rows(second / "sweep")] == [("2", "ok")]


def test_a_preempted_array_task_is_requeued_and_finishes_its_trial(tmp_path: Path) -> None:
    """submitit's local job receives the preemption signal SLURM would send once the trial's run
    has a checkpoint; the task is requeued and its pipeline resumes in the same folder."""
    import time

    from vom_torchrl.pipeline.config import PipelineConfig
    from vom_torchrl.pipeline.executors import SlurmSettings, executor_settings
    from vom_torchrl.pipeline.executors.slurm import submitit_executor
    from vom_torchrl.sweep.engines.slurm import TrialTask
    from vom_torchrl.sweep.space import Space, trial_id

    config = sweep_config(_sweep_file(tmp_path, trials=1), ["train.total_frames=3000"])
    point = next(Space(config.space).grid())
    engine = submitit_executor(executor_settings(PipelineConfig(executor="slurm", slurm=SlurmSettings(cluster="local")),
                                                 tmp_path),
                               max_num_timeout=1)
    job = engine.submit(TrialTask(), config, 0, point, 1)
    folder = tmp_path / "sweep" / "trials" / trial_id(point)
    deadline = time.monotonic() + 240
    while not (folder / "arms" / "nom-s0" / "checkpoint.pt").is_file():
        assert time.monotonic() < deadline and not job.done(), "the trial made no checkpoint"
        time.sleep(0.2)
    for task in _children(job._process.pid):  # the task under submitit's local controller
        os.kill(task, signal.SIGUSR2)  # as SLURM signals a job before preempting it or at its time limit
    row = job.result()
    assert row["status"] == "ok" and json.loads((folder / "trial.json").read_text())["status"] == "ok"
    assert len(json.loads((folder / "provenance.json").read_text())["calls"]) == 2  # started, then requeued


def _children(pid: int) -> list[int]:
    return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def test_a_requeued_trial_task_submits_the_same_call() -> None:
    from vom_torchrl.sweep.engines.slurm import TrialTask

    task = TrialTask()
    again = task.checkpoint("config", 3, {"x": 1}, 2)
    assert again.function is task and again.args == ("config", 3, {"x": 1}, 2)


def test_a_requeued_journal_worker_takes_up_the_trial_it_was_on(tmp_path: Path) -> None:
    from vom_torchrl.sweep.config import SweepConfig
    from vom_torchrl.sweep.engines.journal import _ask, _resumed, study
    from vom_torchrl.sweep.space import Space

    config = SweepConfig(method="optuna", trials=2, out=str(tmp_path), space=RANGE)
    distributions = Space(config.space).optuna_distributions()
    note = tmp_path / "workers" / "0.json"
    first = _ask(study(config, 0), config, distributions, note)
    resumed = _resumed(study(config, 0), note)  # a requeued worker reads the same journal again
    assert resumed.number == first.number and resumed.params == first.params
    study(config, 0).tell(first.number, 1.0)
    assert _resumed(study(config, 0), note) is None and not note.exists()  # finished elsewhere: asks anew
    _ask(study(config, 1), config, distributions, tmp_path / "workers" / "1.json")
    assert _ask(study(config, 0), config, distributions, note) is None  # the study has its two trials


# ---- bad input --------------------------------------------------------------------------------------

@pytest.mark.parametrize("keys, overrides, expected", [
    ({"scheduler": "hyperband"}, ["executor=ray"], "scheduler must be one of none, asha, median, got 'hyperband'"),
    ({"resources_per_trial": {"cpu": 8}}, ["executor=ray", "jobs=2"],
     "resources_per_trial.cpu=8 is more than the local Ray instance's 2 CPUs"),
    ({"method": "optuna", "trials": 2, "space": RANGE, "journal": "/dev/null/study.journal"},
     ["executor=slurm", "slurm.cluster=local"], "journal /dev/null/study.journal is not writable"),
])
def test_bad_engine_keys_are_one_line_before_anything_is_written(keys: dict, overrides: list[str], expected: str,
                                                                   tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", str(_sweep_file(tmp_path, **keys)), *overrides]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err
    assert not (tmp_path / "sweep").exists()

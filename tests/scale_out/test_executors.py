"""The pipeline's jobs on every executor: local worker processes, a local Ray cluster, and
submitit's local executor standing in for SLURM. Each must give the numbers the local one gives,
and a failed job must be reported with its log while every job that does not need it finishes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scale_out import graph_steps
from tests.scale_out.conftest import tiny_recipe
from vom_torchrl.cli import main
from vom_torchrl.errors import VomError
from vom_torchrl.pipeline.config import PipelineConfig, pipeline_config
from vom_torchrl.pipeline.executors import (
    Executor, ExecutorSettings, SlurmSettings, executor_settings, make_executor,
)
from vom_torchrl.pipeline.executors.in_process import InProcessExecutor
from vom_torchrl.pipeline.run import run_pipeline
from vom_torchrl.pipeline.steps import Step, StepFailed, StepOutcome, check_graph

#: integration checks: pipelines on every engine; `pytest -m "not slow"` leaves them out
# one worker for the module: its tests share the Ray cluster and the local numbers they compare with
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

ENGINES = ["local", "ray", "slurm"]


def _executor(name: str, folder: Path) -> Executor:
    """Engine ``name``'s executor, or ``in_process``: the steps of a one-CPU sweep trial, run where
    the trial's job runs."""
    if name == "in_process":
        return InProcessExecutor(_settings("local", folder))
    return make_executor(_settings(name, folder))


def _settings(name: str, folder: Path, cluster: str | None = "local") -> ExecutorSettings:
    """A pipeline's executor keys as ``vom run`` reads them, with engine ``name``."""
    keys = PipelineConfig(executor=name, jobs=2, slurm=SlurmSettings(cluster=cluster), progress=False)
    return executor_settings(keys, folder)


@pytest.mark.parametrize("engine", [*ENGINES, "in_process"], indirect=True)
def test_a_failed_job_is_reported_with_its_log_and_the_others_finish(engine: str, tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    steps = [
        Step("a", "s", graph_steps.write, (str(tmp_path / "a.txt"), "A"), log=str(logs / "a.log")),
        Step("b", "s", graph_steps.boom, ("the b job breaks",), log=str(logs / "b.log")),
        Step("c", "s", graph_steps.write, (str(tmp_path / "c.txt"), "C"), needs=("b",), log=str(logs / "c.log")),
        Step("d", "s", graph_steps.write, (str(tmp_path / "d.txt"), "D"), needs=("a",), log=str(logs / "d.log")),
    ]
    result = _executor(engine, tmp_path).run(steps, [])
    outcomes = result.outcomes
    assert outcomes["a"].ok and outcomes["d"].ok and outcomes["d"].value == "D"
    assert (tmp_path / "a.txt").read_text() == "A" and (tmp_path / "d.txt").read_text() == "D"
    assert not outcomes["b"].ok and outcomes["b"].error == "ValueError: the b job breaks"
    assert outcomes["b"].log == str(logs / "b.log")
    log = (logs / "b.log").read_text()
    assert "about to fail" in log and "Traceback" in log and "ValueError: the b job breaks" in log
    assert not outcomes["c"].ok and outcomes["c"].error == "not run: b failed" and not (tmp_path / "c.txt").exists()
    message = str(StepFailed(result.failed()))
    assert message.startswith("2 job(s) failed; the others' results are kept: ")
    assert f"b: ValueError: the b job breaks (log: {logs / 'b.log'})" in message


def _numbers(out: Path) -> dict:
    """results.json without the wall clock, which no two runs share."""
    results = json.loads((out / "results.json").read_text())
    del results["wall_clock_s"]
    return results


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("local")
    run_pipeline(pipeline_config(tiny_recipe(folder), [f"out={folder / 'run'}"]))
    return _numbers(folder / "run")


@pytest.fixture(scope="module")
def ray_run(tmp_path_factory: pytest.TempPathFactory, ray_cluster: None) -> Path:
    """The tiny pipeline run on the package's Ray cluster, once for the tests that read it."""
    folder = tmp_path_factory.mktemp("ray")
    run_pipeline(pipeline_config(tiny_recipe(folder), [f"out={folder / 'run'}", "executor=ray"]))
    return folder / "run"


@pytest.mark.parametrize("engine", ["ray", "slurm"])
def test_the_pipeline_gives_the_local_numbers_on_every_engine(engine: str, local_run: dict, tmp_path: Path,
                                                             request: pytest.FixtureRequest) -> None:
    if engine == "ray":
        out = request.getfixturevalue("ray_run")
    else:
        out = tmp_path / "run"
        run_pipeline(pipeline_config(tiny_recipe(tmp_path), [f"out={out}", "executor=slurm", "slurm.cluster=local"]))
        assert any((out / "submitit").rglob("*_log.out"))  # submitit's own files stay in the run folder
    assert _numbers(out) == local_run
    assert sorted(p.name for p in (out / "logs").iterdir()) == [
        "dataset.log", "iicr-tom-s0.log", "model-vae.log", "nom-s0.log", "tom-s0.log"]


def test_a_run_finished_on_one_engine_is_reused_by_another(ray_run: Path) -> None:
    result = ray_run / "arms" / "tom-s0" / "result.json"
    written = result.stat().st_mtime_ns
    run_pipeline(pipeline_config(ray_run.parent / "tiny.yaml", [f"out={ray_run}", "executor=local"]))
    assert result.stat().st_mtime_ns == written  # read back, not trained again


def test_a_missing_engine_names_its_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if it were not installed
    with pytest.raises(VomError, match=r"^executor 'ray' needs ray, which is not installed: "
                                       r"pip install 'vom-torchrl\[ray\]'$"):
        make_executor(_settings("ray", Path("runs"), cluster=None))
    monkeypatch.setitem(sys.modules, "submitit", None)
    with pytest.raises(VomError, match=r"^executor 'slurm' needs submitit, which is not installed: "
                                       r"pip install 'vom-torchrl\[slurm\]'$"):
        make_executor(_settings("slurm", Path("runs"), cluster=None))


def test_slurm_without_a_cluster_refuses_rather_than_running_here(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)  # a machine with no SLURM client
    for cluster in ([], ["slurm.cluster=slurm"]):
        assert main(["run", "--config", str(tiny_recipe(tmp_path)), f"out={tmp_path / 'x'}", "executor=slurm",
                     *cluster]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert "executor 'slurm' finds no SLURM here (no sbatch or srun on the PATH)" in err, err
    assert not (tmp_path / "x").exists()
    make_executor(_settings("slurm", tmp_path))  # asked for: allowed


def test_sbatch_options_reach_submitit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import submitit

    seen = {}

    class Recording:
        def __init__(self, folder, cluster, **kwargs):
            seen["cluster"] = cluster

        def update_parameters(self, **parameters):
            seen.update(parameters)

    monkeypatch.setattr(submitit, "AutoExecutor", Recording)
    config = pipeline_config(tiny_recipe(tmp_path), ["executor=slurm", "slurm.cluster=local",
                                                     "slurm.additional_parameters={account: proj1, qos: low}"])
    make_executor(executor_settings(config, tmp_path))._engine()
    assert seen["slurm_additional_parameters"] == {"account": "proj1", "qos": "low"} and seen["cluster"] == "local"


def test_bad_executor_keys_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for override, expected in [("executor=dask", "unknown executor 'dask'; known executors: local, ray, slurm"),
                               ("slurm.time_min=0", "slurm.time_min must be at least 1, got 0"),
                               ("slurm.cluster=mars", "slurm.cluster must be null, slurm, local or debug")]:
        assert main(["run", "--config", str(tiny_recipe(tmp_path)), f"out={tmp_path / 'x'}", override]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err
    assert not (tmp_path / "x").exists()


def test_a_graph_that_needs_a_later_or_missing_job_is_refused() -> None:
    a, b = Step("a", "s", graph_steps.write, needs=("b",)), Step("b", "s", graph_steps.write)
    with pytest.raises(VomError, match="job a needs b, which no earlier job makes"):
        check_graph([a, b])
    with pytest.raises(VomError, match="two jobs would write one output: b"):
        check_graph([b, b])


def test_a_failed_job_stops_the_report_with_every_failure() -> None:
    failed = [StepOutcome("runs/x/arms/tom-s0", False, error="out of memory", log="runs/x/logs/tom-s0.log")]
    assert str(StepFailed(failed)) == ("1 job(s) failed; the others' results are kept: runs/x/arms/tom-s0: "
                                       "out of memory (log: runs/x/logs/tom-s0.log)")


def test_jobs_failing_for_one_cause_are_said_once_with_a_count() -> None:
    failed = [StepOutcome(f"runs/x/arms/nom-s{s}", False, error="no vmas", log=f"runs/x/logs/nom-s{s}.log")
              for s in range(20)] + [StepOutcome("runs/x/dataset", False, error="disk full")]
    assert str(StepFailed(failed)) == ("21 job(s) failed; the others' results are kept: no vmas: 20 jobs "
                                       "(runs/x/arms/nom-s0 and 19 more; log: runs/x/logs/nom-s0.log); "
                                       "runs/x/dataset: disk full")

"""``vom sweep``: the space and its trials, a grid on the local executor and on Ray with the same
numbers, resuming, an Optuna study that asks the same trials from the same history, and bad sweep
files in one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.scale_out.conftest import SWEEP_SPACE, sweep_file, sweep_rows
from vom_torchrl.cli import main
from vom_torchrl.errors import VomError
from vom_torchrl.sweep.config import SweepConfig, sweep_config
from vom_torchrl.sweep.engines.batched import ask_optuna as _ask_optuna
from vom_torchrl.sweep.run import run_sweep
from vom_torchrl.sweep.space import Space, trial_id

#: integration checks: sweeps on every engine; `pytest -m "not slow"` leaves them out
# one worker for the module: its tests share the Ray cluster and the local numbers they compare with
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]


def test_the_grid_is_the_product_in_order_and_each_point_its_overrides() -> None:
    space = Space({**SWEEP_SPACE, "arms": [["nom"], ["nom", "tom"]]})
    grid = list(space.grid())
    assert len(grid) == space.size() == 8
    assert grid[0] == {"train.lr_actor": 1.0e-3, "schedule": "slow", "arms": '["nom"]'}
    assert grid[1]["arms"] == '["nom", "tom"]' and grid[2]["schedule"] == "fast"  # the last key varies fastest
    assert space.overrides(grid[3]) == ["train.lr_actor=0.001", "train.updates_per_batch=4", "train.batch_size=16",
                                        'arms=["nom", "tom"]']
    assert trial_id(grid[3]) == trial_id(dict(reversed(list(grid[3].items()))))  # the key order does not matter
    assert len({trial_id(p) for p in grid}) == 8


def test_bad_spaces_are_refused() -> None:
    with pytest.raises(VomError, match="a grid needs listed values; train.tau is a range"):
        list(Space({"train.tau": {"low": 1e-3, "high": 1e-2}}).grid())
    with pytest.raises(VomError, match="space.train.tau: a range needs numbers low < high"):
        Space({"train.tau": {"low": 1e-2, "high": 1e-3}})
    with pytest.raises(VomError, match="space.x lists no values"):
        Space({"x": []})
    with pytest.raises(VomError, match="the sweep's space is empty"):
        Space({})


def test_keys_the_sweep_lacks_go_to_every_trial(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text('recipe: tiny.yaml\noverrides: ["seeds=[0]"]\nspace: {train.tau: [0.1]}\n')
    config = sweep_config(path, ["out=elsewhere", "executor=ray", "train.total_frames=100"])
    assert config.out == "elsewhere" and config.recipe == str(tmp_path / "tiny.yaml")
    assert config.overrides == ["seeds=[0]", "executor=ray", "train.total_frames=100"]


def test_an_optuna_sweep_without_optuna_names_its_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "optuna", None)  # `import optuna` now fails as if it were not installed
    path = sweep_file(tmp_path, method="optuna", trials=2)
    with pytest.raises(VomError, match=r"^method optuna needs optuna, which is not installed: "
                                       r"pip install 'vom-torchrl\[sweep\]'$"):
        run_sweep(sweep_config(path))


def test_optuna_asks_the_same_trials_from_the_same_history() -> None:
    pytest.importorskip("optuna")
    space = Space({"train.lr_actor": {"low": 1e-4, "high": 1e-2, "log": True}, "schedule": SWEEP_SPACE["schedule"]})
    config = SweepConfig(method="optuna", trials=6, parallel_trials=2)
    rows = {"a": {"trial": "0", "id": "a", "status": "ok", "objective": "-3.5", "train.lr_actor": "0.001",
                  "schedule": "fast"},
            "b": {"trial": "1", "id": "b", "status": "failed", "objective": "", "train.lr_actor": "0.0002",
                  "schedule": "slow"}}
    first, again = _ask_optuna(config, space, rows), _ask_optuna(config, space, rows)
    assert first == again and [n for n, _ in first] == [2, 3]
    assert all(1e-4 <= a["train.lr_actor"] <= 1e-2 and a["schedule"] in ("slow", "fast") for _, a in first)
    assert _ask_optuna(SweepConfig(method="optuna", trials=2), space, rows) == []  # the study is full


@pytest.mark.slow
def test_a_rerun_with_more_trials_reuses_the_first_calls_dataset(tmp_path: Path) -> None:
    """The trials that share stages 1-2 are found on disk, not in a map of the first call."""
    pytest.importorskip("optuna")
    space = {"train.lr_actor": {"low": 1.0e-4, "high": 1.0e-2, "log": True}}
    path = sweep_file(tmp_path, method="optuna", trials=1, parallel_trials=1, space=space)
    run_sweep(sweep_config(path))
    run_sweep(sweep_config(path, ["trials=2"]))
    rows = sweep_rows(tmp_path / "sweep")
    assert [r["status"] for r in rows] == ["ok", "ok"] and rows[0]["id"] != rows[1]["id"]
    inodes = {(tmp_path / "sweep" / "trials" / r["id"] / "dataset.safetensors").stat().st_ino for r in rows}
    assert len(inodes) == 1  # the second call linked the first call's dataset


def test_a_csv_row_reads_back_as_the_point_it_was() -> None:
    space = Space({"train.lr_actor": {"low": 1e-4, "high": 1e-2, "log": True}, "train.batch_size": [16, 32],
                   "schedule": SWEEP_SPACE["schedule"]})
    point = {"train.lr_actor": 0.000123456789, "train.batch_size": 32, "schedule": "fast"}
    assert space.assignment_of({k: str(v) for k, v in point.items()}) == point
    with pytest.raises(VomError, match="not among the sweep's values"):
        space.assignment_of({"train.lr_actor": "0.001", "train.batch_size": "64", "schedule": "fast"})


def test_optuna_reads_rows_of_this_call_and_of_the_csv_alike() -> None:
    """A list dimension's value is an int in a row made by this call and text in one read back."""
    pytest.importorskip("optuna")
    space = Space({"train.lr_actor": {"low": 1e-4, "high": 1e-2, "log": True}, "train.batch_size": [16, 32]})
    config = SweepConfig(method="optuna", trials=4, parallel_trials=1)
    fresh = {"a": {"trial": 0, "id": "a", "status": "ok", "objective": "-3.5", "train.lr_actor": 0.001,
                   "train.batch_size": 16}}
    read = {"a": {k: str(v) for k, v in fresh["a"].items()}}
    assert _ask_optuna(config, space, fresh) == _ask_optuna(config, space, read)


@pytest.mark.parametrize(("damage", "expected"), [
    ({"sweep.yaml": "space: [unclosed\n"}, "damaged sweep file"),
    ({"sweep.yaml": "- a list\n"}, "it holds a list, not the sweep's keys"),
    ({"stages.json": "[1]"}, "corrupt sweep stages record manifest"),
    ({"stages.json": '{"settings": 3}'}, "every value must be a trial folder"),
    ({"trials.csv": "trial,id,status,objective,wall_clock_s,job_seconds,train.lr_actor,schedule,error\nx,,ok\n"},
     "trials.csv line 2 is damaged"),
    ({"trials.csv": "trial,id,status,objective,wall_clock_s,job_seconds,train.lr_actor,schedule,error\n"
                    "0,a,ok,not-a-number,1,1,0.001,fast,\n"}, "trials.csv line 2 is damaged"),
])
def test_a_damaged_sweep_folder_is_one_line(damage: dict, expected: str, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    from omegaconf import OmegaConf

    path = sweep_file(tmp_path)
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "sweep.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(sweep_config(path))))
    for name, text in damage.items():
        (out / name).write_text(text)
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sweep")
    run_sweep(sweep_config(sweep_file(folder)))
    return folder / "sweep"


def test_a_grid_writes_one_row_per_trial_and_a_figure(local_sweep: Path) -> None:
    rows = sweep_rows(local_sweep)
    assert [r["trial"] for r in rows] == ["0", "1", "2", "3"] and {r["status"] for r in rows} == {"ok"}
    assert [(r["train.lr_actor"], r["schedule"]) for r in rows] == [
        ("0.001", "slow"), ("0.001", "fast"), ("0.0003", "slow"), ("0.0003", "fast")]
    for r in rows:  # the objective is the trial's own arm's final greedy return
        result = json.loads((local_sweep / "trials" / r["id"] / "arms" / "nom-s0" / "result.json").read_text())
        assert float(r["objective"]) == pytest.approx(result["final_eval"]["eval/return_mean"], rel=1e-5)
        assert float(r["wall_clock_s"]) > 0 and float(r["job_seconds"]) > 0
    assert (local_sweep / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    datasets = {(local_sweep / "trials" / r["id"] / "dataset.safetensors").stat().st_ino for r in rows}
    assert len(datasets) == 1  # the trials share the first one's dataset


def test_a_finished_sweep_runs_no_trial_again(local_sweep: Path) -> None:
    result = next((local_sweep / "trials").glob("*/arms/nom-s0/result.json"))
    written, table = result.stat().st_mtime_ns, (local_sweep / "trials.csv").read_text()
    run_sweep(sweep_config(local_sweep.parent / "sweep.yaml"))
    assert result.stat().st_mtime_ns == written and (local_sweep / "trials.csv").read_text() == table


def test_a_grid_on_ray_tune_gives_the_local_numbers_and_a_rerun_retrains_nothing_finished(
        ray_cluster: None, local_sweep: Path, tmp_path: Path) -> None:
    """The grid's first trial, then (the table lost) its first two: the second call trains the
    second trial alone."""
    path = sweep_file(tmp_path)
    run_sweep(sweep_config(path, ["executor=ray", "trials=1"]))
    first = _result_times(tmp_path / "sweep")
    assert len(first) == 1
    (tmp_path / "sweep" / "trials.csv").unlink()  # a driver killed before it wrote the table
    run_sweep(sweep_config(path, ["executor=ray", "trials=2"]))
    after = _result_times(tmp_path / "sweep")
    assert len(after) == 2 and {k: after[k] for k in first} == first  # the finished trial was not trained again
    mine = [(r["trial"], r["id"], r["status"], r["objective"]) for r in sweep_rows(tmp_path / "sweep")]
    assert mine == [(r["trial"], r["id"], r["status"], r["objective"]) for r in sweep_rows(local_sweep)][:2]


def test_a_grid_on_slurm_is_job_arrays_and_gives_the_local_numbers(local_sweep: Path, tmp_path: Path) -> None:
    """Through submitit's local executor, the grid's first three trials; ``max_array_size``
    splits them in two arrays."""
    run_sweep(sweep_config(sweep_file(tmp_path), ["executor=slurm", "slurm.cluster=local", "slurm.max_array_size=2",
                                                  "trials=3"]))
    mine = [(r["id"], r["status"], r["objective"]) for r in sweep_rows(tmp_path / "sweep")]
    assert mine == [(r["id"], r["status"], r["objective"]) for r in sweep_rows(local_sweep)][:3]
    calls = json.loads((tmp_path / "sweep" / "slurm_jobs.json").read_text())["calls"]
    assert [len(array) for array in calls[-1]["arrays"]] == [2, 1]


def _result_times(out: Path) -> dict[str, int]:
    return {p.parents[2].name: p.stat().st_mtime_ns for p in (out / "trials").glob("*/arms/*/result.json")}


def test_a_changed_sweep_in_the_same_folder_is_refused(local_sweep: Path) -> None:
    with pytest.raises(VomError, match="holds a sweep with other space"):
        run_sweep(sweep_config(local_sweep.parent / "sweep.yaml", ["space={train.tau: [0.5]}"]))


@pytest.mark.parametrize("keys, expected", [
    ({"method": "random"}, "method must be grid or optuna, got 'random'"),
    ({"method": "optuna"}, "method optuna needs trials"),
    ({"objective_arm": "tom"}, "objective_arm 'tom' is not among the trials' arms (nom)"),
    ({"space": {"train.tau": {"low": 0.1, "high": 0.5}}}, "a grid needs listed values; train.tau is a range"),
    ({"space": {"train.gamma": [3.0]}}, "train.gamma must be in (0, 1], got 3.0"),
    ({"space": {"train.gamma": [0.9, 3.0]}}, "train.gamma must be in (0, 1], got 3.0"),  # a later value, still first
    ({"method": "optuna", "trials": 2, "space": {"train.gamma": {"low": 0.5, "high": 3.0}}},
     "train.gamma must be in (0, 1], got 3.0"),
    ({"parallel_trials": 0}, "parallel_trials must be at least 1, got 0"),
    ({"objective_arm": "tom", "space": {"arms": [["nom"], ["nom", "grover"]]}},
     "trial 0 (arms=[\"nom\"]): objective_arm 'tom' is not among the trials' arms (nom)"),
])
def test_bad_sweep_files_are_one_line(keys: dict, expected: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", str(sweep_file(tmp_path, **keys))]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err
    assert not (tmp_path / "sweep").exists()  # refused before the folder is written: a corrected sweep may use it

"""The schedule sweep's script (``benchmarks/schedule_sweep.py``): the cells it writes, and the
table it reads back at a budget of training seconds, so the figures in docs/performance.md come
from code that is checked."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import pytest

from vom_torchrl.training.logger import FIELDS

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "schedule_sweep.py"
spec = importlib.util.spec_from_file_location("schedule_sweep", SCRIPT)
schedule_sweep = importlib.util.module_from_spec(spec)
spec.loader.exec_module(schedule_sweep)


def written(tmp_path: Path, *extra: str) -> dict:
    out = tmp_path / "sweep.yaml"
    schedule_sweep.main(["write", "--arms", "nom", "tom", "--out", str(out), *extra])
    return json.loads(out.read_text())


def test_the_grid_and_the_quick_default_s_own_cell_each_stop_at_the_budget(tmp_path: Path) -> None:
    cells = written(tmp_path, "--budget", "120")["space"]["schedule"]
    fpu, batch, envs = schedule_sweep.quick_default()
    assert len(cells) == 4 * 3 * 2 + 1 and list(cells)[-1] == f"1/{fpu} b{batch} n{envs}"
    for label, cell in cells.items():
        ratio, b, n = label.split()
        assert cell["train.time_limit_s"] == 120.0
        assert cell["train.batch_size"] == int(b[1:]) and cell["train.num_envs"] == int(n[1:])
        assert cell["train.frames_per_batch"] == cell["train.updates_per_batch"] * int(ratio.split("/")[1])


def test_schedules_keeps_some_cells_and_refuses_an_unknown_one_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep = written(tmp_path, "--schedules", "1/8 b256 n100", "1/20 b256 n100")
    assert sorted(sweep["space"]["schedule"]) == ["1/20 b256 n100", "1/8 b256 n100"]
    with pytest.raises(SystemExit) as stop:
        written(tmp_path, "--schedules", "1/3 b256 n100")
    assert stop.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def fake_trial(folder: Path, trial: int, arm: str, schedule: str, evals: list[tuple[float, float]]) -> None:
    """A finished trial whose run logged (training seconds, greedy return) evaluations, with 2 s
    of evaluation before each, as the loop logs them."""
    run = folder / "trials" / f"t{trial}" / "arms" / f"{arm}-s0"
    run.mkdir(parents=True)
    with (run / "metrics.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(FIELDS)
        for i, (seconds, value) in enumerate(evals):
            frames = 1000 * (i + 1)
            writer.writerows([[frames, "eval/return_mean", value], [frames, "timers/eval_s", 2.0 * (i + 1)],
                              [frames, "timers/wall_clock_s", seconds + 2.0 * (i + 1)]])
    trials = folder / "trials.csv"
    new = not trials.exists()
    with trials.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(["trial", "id", "status", "arms", "schedule"])
        writer.writerow([trial, f"t{trial}", "ok", json.dumps([arm]), schedule])


def test_report_reads_each_cell_at_its_first_evaluation_past_the_budget_as_one_table(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    grid, extra = tmp_path / "grid", tmp_path / "extra"
    fake_trial(grid, 0, "nom", "1/8 b256 n100", [(50.0, -30.0), (101.0, -12.0), (160.0, -11.0)])
    fake_trial(grid, 1, "tom", "1/8 b256 n100", [(100.0, -8.0)])  # ran out of frames first: its last
    fake_trial(extra, 0, "nom", "1/20 b256 n100", [(99.0, -20.0), (130.0, -14.0)])  # read late
    schedule_sweep.main(["report", str(grid), str(extra), "--budget", "100",
                         "--figure", str(tmp_path / "figure.png")])
    table = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 1/")]
    assert table == ["| 1/8 b256 n100 | **-12.00** | **-8.00** |",
                     "| 1/20 b256 n100 | -14.00 *130 s | - |"]
    assert (tmp_path / "figure.png").is_file()

"""The ``vom`` command: the tour end to end on a tiny config, and one-line errors."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from vom_torchrl.cli import main

RECIPE = Path(__file__).parent.parent / "recipes" / "tour.yaml"


def test_tasks(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert "| double_speaker_listener | agent_0 | agent_1 | 16 | 5+5 |" in out


def test_pools(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["pools"]) == 0
    assert "predator_prey/scripted: 5 members" in capsys.readouterr().out


def test_tour_on_both_backends(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["tour", "--config", str(RECIPE), "tasks=[speaker_listener,spread]",
                 "episodes_per_opponent=2", f"output_dir={tmp_path}"])
    assert code == 0
    out = capsys.readouterr().out
    assert "| speaker_listener | vmas |" in out and "| spread | mpe2 |" in out
    rows = list(csv.DictReader((tmp_path / "tour_returns.csv").open()))
    assert len(rows) == 2 * 2 * 5  # tasks x backends x opponents
    assert all(float(r["mean_return"]) < 0 for r in rows)  # every task's reward is a cost
    assert (tmp_path / "tour_returns.md").read_text().startswith("| task | backend |")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["tour", "nonsense=1"], "Key 'nonsense' not in 'TourConfig'"),
        (["tour", "tasks=[chess]"], "unknown task 'chess'"),
        (["tour", "backends=[gym]"], "unknown backend 'gym'"),
        (["tour", "episodes_per_opponent=0"], "episodes_per_opponent must be at least 1"),
        (["tour", "--config", "/no/such.yaml"], "recipe not found: /no/such.yaml"),
        (["tour", "pool=/no/pool.json"], "opponent pool file not found"),
        # choices are checked by the config dataclasses (Literal) as the recipe is read
        (["train", "backend=gym"], "Invalid value 'gym', expected one of ['mpe2', 'vmas']"),
        (["train", "variant=inference", "variant_settings.inference.actor_input=oracle"],
         "variant_settings.inference: Invalid value 'oracle'"),
        (["train", "variant_settings.infrence.lr=1"], "variant_settings for unknown variants 'infrence'"),
    ],
)
def test_bad_input_is_one_line(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vom: error: ") and message in err and "\n" not in err

"""Stage 5: every trained arm played against other pools (``eval_pools``), and leave-one-out
(``holdout``): trained, dataset and embedding networks included, without one member, then played
against it alone."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.pipeline.conftest import tiny_pipeline
from vom_torchrl.config import load_config
from vom_torchrl.errors import VomError
from vom_torchrl.pipeline.config import PipelineConfig
from vom_torchrl.pipeline.run import pool_folder, run_pipeline
from vom_torchrl.training.config import TrainConfig


def test_holdout_trains_on_the_others_and_plays_the_one_left_out() -> None:
    config = PipelineConfig(pool="cyclic3", holdout=1, eval_pools=["scripted:0,1"])
    assert config.split(3) == ("cyclic3:0,2", ["scripted:0,1", "cyclic3:1"])
    assert PipelineConfig(pool="cyclic3", eval_pools=["cyclic3"]).split(3) == ("cyclic3", ["cyclic3"])
    with pytest.raises(VomError, match="0 to 2"):
        PipelineConfig(pool="cyclic3", holdout=3).split(3)


def test_switching_games_play_the_pool_trained_on_and_a_probability_outside_0_1_is_refused() -> None:
    config = PipelineConfig(pool="cyclic3", holdout=1, eval_switch_probs=[0.02, 0.1])
    assert config.switching(config.split(3)[0]) == {"cyclic3:0,2 switch_prob=0.02": ("cyclic3:0,2", 0.02),
                                                   "cyclic3:0,2 switch_prob=0.1": ("cyclic3:0,2", 0.1)}
    with pytest.raises(VomError, match=r"eval_switch_probs must each be in \[0, 1\], got 1.5"):
        load_config(PipelineConfig(), [], ["eval_switch_probs=[0.1,1.5]"])


def test_a_pool_folder_is_one_plain_name() -> None:
    assert pool_folder("cyclic3:0,2") == "cyclic3-0,2"
    assert pool_folder("../pools/mine.json:1") == "pools-mine.json-1"


@pytest.mark.slow
def test_every_arm_plays_the_held_out_member_and_the_eval_pools(tmp_path: Path) -> None:
    out = tmp_path / "holdout"
    config = tiny_pipeline(out, arms=["nom", "oracle_id", "inference"], seeds=[0], holdout=1,
                           eval_pools=["cyclic3:0,1"], eval_pool_episodes=3, eval_switch_probs=[0.5])
    report = run_pipeline(config)
    trained = load_config(TrainConfig(), out / "arms" / "nom-s0" / "config.yaml")
    assert trained.pool == "cyclic3:0,2"
    assert json.loads((out / "dataset.json").read_text())["episodes"] == 2 * config.dataset_episodes
    summary = json.loads((out / "results.json").read_text())["eval_pools"]
    assert set(summary) == {"cyclic3:0,1", "cyclic3:1", "cyclic3:0,2 switch_prob=0.5"}
    assert set(summary["cyclic3:0,2 switch_prob=0.5"]) == {"nom", "oracle_id", "inference"}  # its own pool
    switching = json.loads((out / "eval_pools" / "cyclic3-0,2-switch_prob-0.5" / "nom-s0.json").read_text())
    assert switching["pool"] == "cyclic3:0,2" and switching["switch_prob"] == 0.5
    # oracle_id reads its pool's member ids: it plays a pool of its own size only
    assert set(summary["cyclic3:0,1"]) == {"nom", "oracle_id", "inference"}
    assert set(summary["cyclic3:1"]) == {"nom", "inference"}
    game = json.loads((out / "eval_pools" / "cyclic3-1" / "inference-s0.json").read_text())
    assert game["pool"] == "cyclic3:1" and game["members"] == 1 and game["trained_pool"] == "cyclic3:0,2"
    assert summary["cyclic3:1"]["nom"]["per_seed"] == [game_return(out, "cyclic3-1", "nom-s0")]
    assert summary["cyclic3:1"]["inference"]["true_id_accuracy"] is None  # one member: nothing to tell apart
    assert summary["cyclic3:0,1"]["inference"]["true_id_accuracy"] is not None
    text = report.read_text()
    assert "## Against other pools" in text and "**Against `cyclic3:1`** (1 member," in text
    assert "| oracle_id | not played: it reads its own pool's member ids |" in text
    stamp = (out / "eval_pools" / "cyclic3-1" / "nom-s0.json").stat().st_mtime_ns
    run_pipeline(config)  # resumed: every game is reused, not played again
    assert (out / "eval_pools" / "cyclic3-1" / "nom-s0.json").stat().st_mtime_ns == stamp
    assert report.read_text().split("## Wall clock")[0] == text.split("## Wall clock")[0]  # the call's own clock aside


def game_return(out: Path, pool: str, run: str) -> float:
    return json.loads((out / "eval_pools" / pool / f"{run}.json").read_text())["return"][0]

"""``vom eval``: a trained run played against its own pool, another pool of its task and switching
opponents, from a ``vom train`` folder and a ``vom run`` arm folder alike; bad input refused in one
line with nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vom_torchrl.cli import main
from vom_torchrl.train.run import train
from vom_torchrl.training.config import TrainConfig

TINY = dict(pool="cyclic3", depth=2, width=16, num_envs=10, frames_per_batch=100, total_frames=300, warmup_frames=100,
            updates_per_batch=2, batch_size=16, eval_every=300, eval_episodes=6, checkpoint_every=300, progress=False)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("eval")
    runs = {"nom": root / "nom", "oracle_id": root / "runs" / "arms" / "oracle_id-s0"}  # a vom run arm folder's place
    for variant, run_dir in runs.items():
        train(TrainConfig(variant=variant, run_dir=str(run_dir), **TINY))
    return runs


def test_a_run_plays_its_own_pool_and_another_with_switching(trained, capsys) -> None:
    assert main(["eval", str(trained["nom"]), "episodes=4"]) == 0
    own = json.loads((trained["nom"] / "eval.json").read_text())
    assert own["pool"] == "cyclic3" and own["members"] == 3 and set(own["per_member"]) == {"0", "1", "2"}
    assert "return" in capsys.readouterr().out
    out = trained["nom"] / "other.json"
    assert main(["eval", str(trained["nom"]), "pool=scripted:0,3", "episodes=3", "switch_prob=0.5", f"out={out}"]) == 0
    other = json.loads(out.read_text())
    assert other["pool"] == "scripted:0,3" and other["switch_prob"] == 0.5 and set(other["per_member"]) == {"0", "1"}
    assert other["code"]["vom_torchrl"]


def test_a_vom_run_arm_folder_works_and_oracle_id_keeps_its_pool_size(trained, capsys) -> None:
    assert main(["eval", str(trained["oracle_id"]), "pool=scripted:1,2,4", "episodes=2"]) == 0
    assert json.loads((trained["oracle_id"] / "eval.json").read_text())["members"] == 3
    assert main(["eval", str(trained["oracle_id"]), "pool=scripted", "episodes=2"]) == 2
    assert "oracle_id reads the playing member's id" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "message"), [
    (["RUN_DIR_MISSING"], "no checkpoint.pt"),
    (["pool=thesis_of_nothing"], "pool"),
    ([f"pool={Path(__file__).parents[2] / 'vom_torchrl/opponents/pools/spread/maddpg.json'}"], "made for task spread"),
    (["switch_prob=1.5"], "switch_prob must be in [0, 1]"),
    (["episodes=0"], "episodes must be at least 1"),
    (["backend=gym"], "backend"),
])
def test_bad_input_is_refused_in_one_line_and_writes_nothing(trained, tmp_path: Path, capsys, args, message) -> None:
    run_dir = str(tmp_path / "none") if args == ["RUN_DIR_MISSING"] else str(trained["nom"])
    out = tmp_path / "eval.json"
    overrides = [] if args == ["RUN_DIR_MISSING"] else args
    assert main(["eval", run_dir, *overrides, f"out={out}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vom: error: ") and message in err and "\n" not in err
    assert not out.exists()

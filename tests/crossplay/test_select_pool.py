"""``vom select-pool``: the subset of a cross-played pool with the largest modelling gap, written
only when it reaches the bar, on a matrix whose best subset is known by hand."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from vom_torchrl.cli import main
from vom_torchrl.crossplay.config import CrossPlayConfig
from vom_torchrl.crossplay.select import SelectPoolConfig, best_subset, select_pool
from vom_torchrl.errors import VomError
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.tasks import get_task

SPEAKER_LISTENER = get_task("speaker_listener")

#: members 0, 2 and 4 are each answered badly by the others' best responses (-20); members 1 and
#: 3 are answered almost as well by any best response (-9) as by their own (-8)
APART = {0, 2, 4}


def _cell(i: int, j: int, shift: float) -> float:
    if i == j:
        return -8.0 + shift
    return (-20.0 if {i, j} <= APART else -9.0) + shift


def _cross_play_folder(folder: Path, pool: str = "scripted") -> Path:
    """A cross-play folder as ``vom cross-play`` writes it, with the matrix above over two seeds."""
    folder.mkdir(parents=True)
    config = CrossPlayConfig(task="speaker_listener", pool=pool)
    (folder / "cross_play.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(config)))
    per_seed = [[[_cell(i, j, shift) for j in range(5)] for i in range(5)] for shift in (-0.5, 0.5)]
    matrix = {"members": list(range(5)), "seeds": [0, 1], "per_seed": per_seed,
              "whole_pool": {"per_member": [-10.0] * 5}, "random": {"per_member": [-40.0] * 5},
              "task": "speaker_listener", "pool": pool,
              "pool_digest": OpponentPool.shipped(SPEAKER_LISTENER, pool).digest()}
    (folder / "cross_play.json").write_text(json.dumps(matrix))
    return folder


def test_the_subset_whose_members_need_each_their_own_response_is_chosen(tmp_path: Path) -> None:
    matrix = json.loads((_cross_play_folder(tmp_path / "xp") / "cross_play.json").read_text())
    chosen = best_subset(matrix, 3)
    assert chosen["members"] == [0, 2, 4]
    assert chosen["modelling_gap"][0] == pytest.approx(-8 - -20)  # the shift is the same on and off the diagonal
    assert chosen["gap_share"] == pytest.approx(12 / (-10 - -40))
    assert best_subset(matrix, 2)["members"] == [0, 2]  # the first of the equal best pairs


def test_a_chosen_pool_is_judged_and_written_with_its_command_acceptance_and_matrix(tmp_path: Path) -> None:
    folder = _cross_play_folder(tmp_path / "xp")
    chosen, manifest = select_pool(SelectPoolConfig(cross_play=str(folder), size=3, pool_dir=str(tmp_path / "pools"),
                                                    acceptance_episodes=20))
    pool = OpponentPool.load(manifest, SPEAKER_LISTENER)
    assert pool.name == "diverse" and [m["source_id"] for m in pool.members] == [0, 2, 4]
    assert pool.params["code"].equal(OpponentPool.shipped(SPEAKER_LISTENER).params["code"][[0, 2, 4]])
    assert pool.command == f"vom select-pool {folder} size=3 pool_dir={tmp_path / 'pools'} acceptance_episodes=20"
    assert pool.report["acceptance"]["accepted"] and pool.report["agreement"]["distinct"]
    assert pool.report["selection"]["members"] == chosen["members"] and "mean" not in pool.report["selection"]
    assert pool.report["cross_play"]["pool"] == "scripted"


@pytest.mark.parametrize("overrides, message", [
    (["min_gap_share=0.5"], "no 3 members of pool 'scripted' reach a modelling gap of 50% of random -> whole-pool "
                            "NOM: the best, members [0, 2, 4], has 40% (gap 12.00); no pool written"),
    (["size=6"], "size=6: the matrix has 5 members; a pool chosen from it needs 2 to 5"),
    (["name=scripted"], "was made by vom make-scripted-pools, not vom select-pool"),
    (["name=../x"], "name '../x' is not a plain name"),
    (["min_gap_share=0"], "min_gap_share"),
])
def test_bad_input_and_an_unmet_bar_are_refused_in_one_line_and_write_no_pool(
        tmp_path: Path, capsys, overrides: list[str], message: str) -> None:
    folder = _cross_play_folder(tmp_path / "xp")
    pools = tmp_path / "pools"
    if "name=scripted" in overrides:
        OpponentPool.shipped(SPEAKER_LISTENER).save(pools / "speaker_listener")
    before = sorted(pools.rglob("*")) if pools.exists() else []
    assert main(["select-pool", str(folder), "size=3", f"pool_dir={pools}", *overrides]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert (sorted(pools.rglob("*")) if pools.exists() else []) == before


def test_a_pool_changed_since_it_was_played_is_refused(tmp_path: Path) -> None:
    folder = _cross_play_folder(tmp_path / "xp")
    matrix = json.loads((folder / "cross_play.json").read_text())
    (folder / "cross_play.json").write_text(json.dumps({**matrix, "pool_digest": "sha256:0"}))
    with pytest.raises(VomError, match="changed since .* was played: run vom cross-play again"):
        select_pool(SelectPoolConfig(cross_play=str(folder), size=3, pool_dir=str(tmp_path / "pools")))
    with pytest.raises(VomError, match="is not a vom cross-play folder"):
        select_pool(SelectPoolConfig(cross_play=str(tmp_path), size=3, pool_dir=str(tmp_path / "pools")))

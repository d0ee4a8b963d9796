"""``vom cross-play``: the matrix and its modelling gap on a pool whose answer is known by hand,
a tiny run end to end (and reused when run again), and bad input refused before training."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from vom_torchrl.cli import main
from vom_torchrl.crossplay.run import cross_play_matrix, gap_share, returns_against_members
from vom_torchrl.envs.make_env import resolve_pool
from vom_torchrl.keys import ACTION, OBSERVATION
from vom_torchrl.opponents.reference import decoding_listener
from vom_torchrl.tasks import get_task


class _DecodeAs(nn.Module):
    """A listener that always decodes with one member's code: the best response to that member."""

    def __init__(self, pool, member: int) -> None:
        super().__init__()
        self.decoding = decoding_listener(pool).module
        self.member = member

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.decoding(obs, torch.full(obs.shape[:-1], self.member, dtype=torch.long))


def test_members_that_need_opposite_responses_give_a_gap_known_by_hand() -> None:
    """Two cyclic speakers: decoding with member m's code is the best response to m (its diagonal
    cell is the decoding listener's return against m, exactly), and against the other member it
    heads for the wrong landmark: the gap is the decoder's lead over a listener misled every step."""
    pool = resolve_pool(get_task("speaker_listener"), "cyclic3:0,1")
    rows = {}
    for member in range(2):
        policy = TensorDictModule(_DecodeAs(pool, member), in_keys=[OBSERVATION], out_keys=[ACTION])
        rows[f"m{member}-s0"] = returns_against_members(policy, pool, "vmas", 20, seed=7)
    oracle = returns_against_members(decoding_listener(pool), pool, "vmas", 20, seed=7)
    rows["pool-s0"] = oracle
    matrix = cross_play_matrix(rows, [0, 1], [0])
    assert [matrix["mean"][m][m] for m in range(2)] == pytest.approx(oracle)
    off = [matrix["mean"][0][1], matrix["mean"][1][0]]
    assert matrix["modelling_gap"][0] == pytest.approx(sum(oracle) / 2 - sum(off) / 2)
    assert matrix["modelling_gap"][0] > 10  # the wrong code costs more than the whole pool's NOM spread


TINY = ["pool=cyclic3", "seeds=[0]", "episodes=4", "train.total_frames=500", "train.num_envs=10",
        "train.frames_per_batch=250", "train.warmup_frames=250", "train.updates_per_batch=4", "train.batch_size=32",
        "train.eval_every=250", "train.eval_episodes=6", "train.checkpoint_every=250", "train.depth=2",
        "train.width=16", "progress=false", "jobs=1"]


def test_the_gap_share_has_a_scale_only_where_nom_is_above_random() -> None:
    """One rule for a whole matrix and for vom select-pool's subsets: a negative share would read
    as a pool that punishes modelling, where there is only no scale."""
    assert gap_share(2.0, whole_pool=-10.0, random=-20.0) == pytest.approx(0.2)
    assert gap_share(2.0, whole_pool=-20.0, random=-20.0) is None
    assert gap_share(2.0, whole_pool=-25.0, random=-20.0) is None


@pytest.mark.slow
def test_a_tiny_cross_play_runs_end_to_end_and_is_reused(tmp_path: Path, capsys) -> None:
    out = tmp_path / "xp"
    assert main(["cross-play", "speaker_listener", f"out={out}", *TINY]) == 0
    matrix = json.loads((out / "cross_play.json").read_text())
    assert len(matrix["mean"]) == 3 and all(len(row) == 3 for row in matrix["mean"])
    assert (out / "cross_play.png").stat().st_size > 0 and "modelling gap" in capsys.readouterr().out
    for name in ("m0-s0", "m1-s0", "m2-s0", "pool-s0"):
        assert (out / "best_responses" / name / "result.json").is_file() and (out / "rows" / f"{name}.json").is_file()
    stamps = {p: p.stat().st_mtime_ns for p in (out / "rows").iterdir()}
    assert main(["cross-play", "speaker_listener", f"out={out}", *TINY]) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "rows").iterdir()} == stamps  # every row reused
    assert json.loads((out / "cross_play.json").read_text()) == matrix
    calls = json.loads((out / "provenance.json").read_text())["calls"]
    assert len(calls) == 2 and {"command", "commit"} <= set(calls[0])  # each call's command and commit
    committed = tmp_path / "results" / "pools" / "speaker_listener-cyclic3"
    assert main(["results", "collect", str(out), str(committed)]) == 0  # the small files, no checkpoint
    assert not list(committed.rglob("*.pt")) and (committed / "best_responses" / "m0-s0" / "curve.csv").is_file()
    capsys.readouterr()
    assert main(["results", "table", str(committed.parent)]) == 0
    table = capsys.readouterr().out
    assert "### Cross-play: speaker_listener, pool `cyclic3`" in table and "modelling gap" in table


@pytest.mark.parametrize(("overrides", "message"), [
    (["pool=cyclic3:0"], "needs at least two"),
    (["pool=cyclic3", "members=[0,3]"], "out of range"),
    (["pool=cyclic3", "episodes=0"], "episodes must be at least 1"),
    (["pool=cyclic3", "train.frames_per_batch=7"], "the best responses' schedule"),
    (["pool=cyclic3", "train.variant=tom"], "train.variant=nom"),
])
def test_bad_input_is_refused_in_one_line_before_training(tmp_path: Path, capsys, overrides, message) -> None:
    assert main(["cross-play", "speaker_listener", f"out={tmp_path / 'xp'}", *overrides]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vom: error: ") and message in err and "\n" not in err
    assert not (tmp_path / "xp" / "best_responses").exists()

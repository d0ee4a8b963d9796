"""``benchmarks/opponent_model_steps.py`` on a finished pipeline: retrained with the folder's own
settings to the folder's own step count, the embedding network is the folder's model again (the
same held-out IICR and identification), so its longer runs differ from the folder's by their
steps alone; ``--set`` changes the retrained networks' keys, checked as a recipe's are."""

from __future__ import annotations

from pathlib import Path

import pytest

from vom_torchrl.errors import VomError

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("pipeline")]


def test_retrained_to_the_folder_s_steps_the_network_is_the_folder_s_own(finished: Path, tmp_path: Path,
                                                                         benchmark_script) -> None:
    script = benchmark_script("opponent_model_steps")
    out = tmp_path / "steps.md"
    assert script.main([str(finished), "--steps", "20", "--out", str(out)]) == 0
    own, retrained = [line.split("|")[4:6] for line in out.read_text().splitlines() if "| 0 | 20 |" in line]
    assert own == retrained


def test_set_changes_the_retrained_networks_keys_and_refuses_one_out_of_range(finished: Path, tmp_path: Path,
                                                                              benchmark_script) -> None:
    script = benchmark_script("opponent_model_steps")
    out = tmp_path / "wider.md"
    assert script.main([str(finished), "--steps", "20", "--set", "width=8", "z_dim=2", "--out", str(out)]) == 0
    assert "| retrained (width=8, z_dim=2) | 0 | 20 |" in out.read_text()
    with pytest.raises(VomError, match="width must be at least 1"):
        script.main([str(finished), "--steps", "20", "--set", "width=0"])

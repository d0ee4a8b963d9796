"""``benchmarks/reference_learner_return.py`` on a finished pipeline: played on an arm's own
evaluation episodes, the reference learner scores what the run's figures draw for it (the decoding
listener of ``pretraining/references.py``, on the same env and seed), seed by seed."""

from __future__ import annotations

from pathlib import Path

import pytest

from vom_torchrl.config import load_saved_config
from vom_torchrl.pretraining.references import reference_returns
from vom_torchrl.training.config import TrainConfig

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("pipeline")]


def test_the_reference_learner_scores_on_the_arm_s_episodes_what_its_figure_line_does(
        finished: Path, tmp_path: Path, benchmark_script) -> None:
    script = benchmark_script("reference_learner_return")
    out = tmp_path / "reference.md"
    assert script.main([str(finished), "--arms", "nom", "tom", "--out", str(out)]) == 0
    rows = [line.split("|")[1:-1] for line in out.read_text().splitlines() if line.startswith("| 0 |")
            or line.startswith("| 1 |")]
    assert [r[1].strip() for r in rows] == ["decoding listener"] * 2
    for seed, row in enumerate(rows):
        config = load_saved_config(TrainConfig(), finished / "arms" / f"nom-s{seed}" / "config.yaml")
        assert float(row[2]) == pytest.approx(reference_returns(config)["decoding listener"], abs=0.005)

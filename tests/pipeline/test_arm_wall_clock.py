"""``benchmarks/arm_wall_clock.py`` on a finished pipeline's collected results: every arm's row is
the mean of its runs' ``wall_clock_s``, its ratio is taken to the baseline arm's mean, and a folder
without the baseline is refused in one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vom_torchrl.cli import main
from vom_torchrl.errors import VomError

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("pipeline")]


def test_each_arm_s_wall_clock_and_its_ratio_come_from_its_runs_result_files(
        finished: Path, tmp_path: Path, benchmark_script) -> None:
    script = benchmark_script("arm_wall_clock")
    committed, out = tmp_path / "results" / "speaker_listener", tmp_path / "clocks.md"
    assert main(["results", "collect", str(finished), str(committed)]) == 0
    assert script.main([str(committed), "--out", str(out)]) == 0
    rows = {r[2].strip(): r for r in (line.split("|") for line in out.read_text().splitlines())
            if len(r) > 2 and r[1].strip() == str(committed)}

    def clocks(arm: str) -> list[float]:
        return [json.loads((finished / "arms" / f"{arm}-s{s}" / "result.json").read_text())["wall_clock_s"]
                for s in (0, 1)]

    nom, tom = sum(clocks("nom")) / 2, sum(clocks("tom")) / 2
    assert rows["nom"][3].strip() == "2" and rows["nom"][5].strip() == "1.00"
    assert rows["tom"][4].strip().startswith(f"{tom:.0f} (")
    assert rows["tom"][5].strip() == f"{tom / nom:.2f}"
    with pytest.raises(VomError, match="holds no 'liam' arm"):
        script.main([str(committed), "--baseline", "liam"])

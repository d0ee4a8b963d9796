"""A run folder's saved config records its ``imports:``; reading it never imports them. A module
on the path named by a planted config would otherwise run its code on ``vom plot``, ``vom eval``
or a rerun of ``vom run`` over the folder."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from vom_torchrl.cli import main
from vom_torchrl.pipeline.stages import refuse_changed_run
from vom_torchrl.train.run import train

PLANTED = "planted_by_someone_else"


@pytest.fixture
def planted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A module on the path that leaves a marker file when imported; returns the marker's path."""
    marker = tmp_path / "it ran"
    modules = tmp_path / "modules"
    modules.mkdir()
    (modules / f"{PLANTED}.py").write_text(f"open({str(marker)!r}, 'w').write('code ran')\n")
    monkeypatch.syspath_prepend(str(modules))
    return marker


def _plant(run_dir: Path) -> None:
    config = run_dir / "config.yaml"
    config.write_text(config.read_text().replace("imports: []", f"imports:\n- {PLANTED}"))
    assert PLANTED in config.read_text()


def test_no_command_imports_what_a_run_folder_names(tiny, tmp_path: Path, planted: Path) -> None:
    config = tiny(run_dir=str(tmp_path / "run"))
    train(config)
    run_dir = Path(config.run_dir)
    _plant(run_dir)
    assert main(["plot", str(run_dir), "--out", str(tmp_path / "curves.png")]) in (None, 0)
    assert main(["eval", str(run_dir), "episodes=1"]) in (None, 0)
    refuse_changed_run(replace(config))  # what a rerun of vom run reads of each arm folder
    assert not planted.exists(), "a planted config's imports ran"

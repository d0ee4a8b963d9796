"""A write that fails on an open file (a full disk) names the file it was writing, and leaves
neither a half-written file nor a temp file behind."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from vom_torchrl.io import atomic_write
from vom_torchrl.training.logger import MetricsLogger


def _full(path: Path) -> None:
    path.write_text("half")
    raise OSError(errno.ENOSPC, "No space left on device")  # as a failed write(2): no file name


def test_an_atomic_write_on_a_full_disk_names_its_file_and_leaves_the_old_one(tmp_path: Path) -> None:
    target = tmp_path / "result.json"
    target.write_text("old")
    with pytest.raises(OSError) as caught:
        atomic_write(target, _full)
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(target)
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_a_metrics_row_on_a_full_disk_names_the_csv(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    logger = MetricsLogger(tmp_path, {})

    def full_open(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "open", full_open)
    with pytest.raises(OSError) as caught:
        logger.log(100, {"eval/return_mean": 1.0})
    assert caught.value.filename == str(tmp_path / "metrics.csv")

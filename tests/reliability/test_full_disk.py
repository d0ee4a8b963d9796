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
        logger.log_metrics({"eval/return_mean": 1.0}, step=100)
    assert caught.value.filename == str(tmp_path / "metrics.csv")


def test_a_checkpoint_that_does_not_read_back_keeps_the_previous_one(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    from vom_torchrl.errors import VomError
    from vom_torchrl.training.checkpoint import read_checkpoint, save_checkpoint

    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"identity": {}, "frames": 100, "w": torch.ones(3)})
    written = Path.write_bytes

    def flipping(self: Path, data: bytes) -> int:  # a disk that flips a bit on the way
        return written(self, data[:10] + bytes([data[10] ^ 1]) + data[11:])

    monkeypatch.setattr(Path, "write_bytes", flipping)
    with pytest.raises(VomError, match="did not read back as written"):
        save_checkpoint(path, {"identity": {}, "frames": 200, "w": torch.zeros(3)})
    monkeypatch.undo()
    assert read_checkpoint(path)["frames"] == 100 and [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]

"""Atomic file writes: a killed run never leaves a half-written file behind."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from vom_torchrl.errors import VomError


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def read_manifest_and_tensors(manifest_path: Path, tensors_path: Path, what: str) -> tuple[Any, dict[str, torch.Tensor]]:
    """A JSON manifest and the safetensors file beside it, with one-line errors naming ``what``.

    Neither format can carry code, so reading them executes nothing from the files.
    """
    for p in (manifest_path, tensors_path):
        if not p.is_file():
            raise VomError(f"{what} file not found: {p}")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise VomError(f"corrupt {what} manifest {manifest_path}: {err}") from None
    try:
        tensors = load_file(str(tensors_path))
    except (SafetensorError, OSError, ValueError) as err:
        raise VomError(f"corrupt {what} tensors {tensors_path}: {str(err).splitlines()[0]}") from None
    return manifest, tensors

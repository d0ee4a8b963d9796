"""Checkpoints: written atomically, loaded with ``weights_only=True`` so a file cannot run code."""

from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import Any

import torch

from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write

FORMAT_VERSION = 2  # 2: optimisers and replay per learner, by name
#: the config keys a resumed run must share with the checkpoint it resumes
IDENTITY_KEYS = ("task", "backend", "variant", "learner", "pool", "opponent_model", "seed", "num_envs", "depth", "width")


def run_identity(config: Any) -> dict[str, Any]:
    """What a checkpoint must match to be resumed: the identity keys, with the opponent model named
    by a digest of its weights rather than its path, so that a moved run folder still resumes and
    a different model at the same path does not."""
    identity = {k: getattr(config, k) for k in IDENTITY_KEYS}
    if identity["opponent_model"] is not None:
        weights = Path(identity["opponent_model"]).with_suffix(".safetensors")
        if not weights.is_file():
            raise VomError(f"opponent model file not found: {weights}")
        identity["opponent_model"] = "sha256:" + hashlib.sha256(weights.read_bytes()).hexdigest()[:16]
    return identity


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` (tensors, numbers, strings, nested dicts) through a temp file and rename."""
    buffer = io.BytesIO()
    torch.save({"format_version": FORMAT_VERSION, **state}, buffer)
    return atomic_write(path, lambda p: p.write_bytes(buffer.getvalue()))


def load_checkpoint(path: str | Path, identity: dict[str, Any]) -> dict[str, Any]:
    """Load a checkpoint and refuse one whose run identity differs from ``identity``."""
    path = Path(path)
    if not path.is_file():
        raise VomError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as err:  # torch raises several types for a damaged or foreign file
        raise VomError(f"cannot load checkpoint {path}: {str(err).splitlines()[0]}") from None
    if not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION or "identity" not in state:
        raise VomError(f"{path} is not a vom-torchrl checkpoint of format {FORMAT_VERSION}")
    found = state["identity"]
    diff = [f"{k}={found.get(k)!r} (this run: {identity[k]!r})" for k in identity if found.get(k) != identity[k]]
    if diff:
        raise VomError(f"checkpoint {path} belongs to another run: {', '.join(diff)}")
    return state

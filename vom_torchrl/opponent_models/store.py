"""An opponent model's files: ``NAME.safetensors`` (weights) and ``NAME.json`` (what it is and
fits); loading rebuilds the kind's encoder from the manifest and never runs code from a file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safetensors.torch import save_file
from tensordict.nn import TensorDictModuleBase

from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.io import atomic_write, atomic_write_text, read_manifest_and_tensors, require_fields
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponent_models.kinds import get_opponent_model
from vom_torchrl.opponent_models.train import OpponentModel
from vom_torchrl.tasks import TaskSpec

MODEL_FORMAT = "vom-torchrl/opponent-model"


def save_opponent_model(path: str | Path, model: OpponentModel, dataset: OpponentDataset,
                        config: OpponentModelConfig, made_with: dict[str, Any] | None = None) -> Path:
    """``NAME.safetensors`` (the encoder's weights) and ``NAME.json`` (what it is, what it fits,
    and ``made_with``: the settings its maker names, for a caller that reuses the file)."""
    path = Path(path).with_suffix(".safetensors")
    weights = {k: v.contiguous() for k, v in model.encoder.state_dict().items()}
    atomic_write(path, lambda p: save_file(weights, str(p)))
    manifest = {
        "format": MODEL_FORMAT, "kind": model.kind, "task": dataset.task.name, "pool": dataset.pool,
        "pool_size": dataset.pool_size, "z_dim": config.z_dim, "width": config.width,
        "iicr_held_out": model.history[-1]["opponent_model/iicr_held_out"],
        **({"made_with": made_with} if made_with else {}),
    }
    atomic_write_text(path.with_suffix(".json"), json.dumps(manifest, indent=2) + "\n")
    return path


def load_opponent_model(path: str | Path, task: TaskSpec, pool: str) -> tuple[TensorDictModuleBase, dict[str, Any]]:
    """The trained encoder and its manifest; refuses a model of another task or pool."""
    path = Path(path).with_suffix(".safetensors")
    manifest, weights = read_manifest_and_tensors(path.with_suffix(".json"), path, "opponent model")
    if manifest.get("format") != MODEL_FORMAT:
        raise VomError(f"{path.with_suffix('.json')} is not an opponent model manifest")
    require_fields(manifest, {"kind": str, "task": str, "pool": str, "z_dim": (int, 1, 4096),
                              "width": (int, 1, 65_536), "iicr_held_out": float}, "opponent model",
                   path.with_suffix(".json"))
    if manifest["task"] != task.name or manifest["pool"] != pool:
        raise VomError(f"opponent model {path} was trained on {manifest['task']} against pool "
                       f"{manifest['pool']!r}, not {task.name} against {pool!r}")
    recorded = OpponentModelConfig(kind=manifest["kind"], z_dim=manifest["z_dim"], width=manifest["width"])
    encoder = get_opponent_model(recorded.kind).encoder(task, recorded)
    try:
        encoder.load_state_dict(weights)
    except RuntimeError as err:
        raise VomError(f"opponent model {path} does not match its manifest: {first_line(err)}") from None
    return encoder, manifest

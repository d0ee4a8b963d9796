"""Checkpoints: written atomically, loaded with ``weights_only=True`` so a file cannot run code,
and checked against a digest so that a damaged one is refused rather than loaded.

The file is torch's serialisation of the state followed by a trailer: :data:`DIGEST_MARK` and the
SHA-256 of everything before it. One flipped byte anywhere changes the digest.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.io import atomic_write
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.training.config import TrainConfig

FORMAT_VERSION = 5  # 5: the payload's digest; 4: the pool by digest; 3: the whole run identity
#: what separates the payload from its SHA-256 at the end of the file
DIGEST_MARK = b"\nvom-torchrl sha256:"
DIGEST_BYTES = hashlib.sha256().digest_size
TRAILER = len(DIGEST_MARK) + DIGEST_BYTES
#: keys that say where a run lives and how it reports, which change none of its numbers: a resumed
#: run (or a pipeline reusing a run folder) may change them (``tests/training/test_resume_keys.py``
#: resumes with each one changed). Every other key is the run's identity, refused by name when a
#: resume changes it: ``checkpoint_every`` seeds the segments, ``eval_every`` moves the evaluations
#: within them (they draw from the stream training draws from), ``compile`` rounds otherwise (to
#: float32 rounding), and ``threads`` may reorder a sum.
REPORTING_KEYS = ("run_dir", "progress", "wandb", "wandb_project", "imports")
#: the budgets: a run may be resumed to train for longer
BUDGET_KEYS = ("total_frames", "time_limit_s")
#: keys a resumed run may change, applied to the restored run (the learning rates and clipping to
#: its restored optimisers: a run stopped by a NaN resumes at a lower rate); a pipeline reusing a
#: finished run still counts them as another experiment
RESUMABLE_KEYS = ("eval_episodes", "lr_actor", "lr_critic", "grad_clip",
                  "variant_settings.lr", "variant_settings.grad_clip")


def run_identity(config: Any, pool: OpponentPool | None, digest: bool = True) -> dict[str, Any]:
    """What makes two configs the same run: every key but the reporting ones and the budget (the
    one rule both a resumed checkpoint and a pipeline reusing a run folder apply).

    The opponent model and ``pool`` (the one the run plays, as its caller resolved it; None for a
    run against no pool, a pretraining team) are named by digests of their weights rather than by
    their paths, so that a moved run folder or pool file still resumes and a different model or pool
    at the same path does not; without ``digest`` the pool keeps its name and the model is left out,
    for a caller (the pipeline) that places the files itself and checks them by digest.
    """
    identity = {k: v for k, v in asdict(config).items() if k not in REPORTING_KEYS and k not in BUDGET_KEYS}
    if "variant_settings" in identity:  # only this run's variant's settings touch it, key by key
        settings = identity.pop("variant_settings").get(identity["variant"], {})
        identity.update({f"variant_settings.{k}": v for k, v in settings.items()})
    if not digest:
        identity.pop("opponent_model", None)
        return identity
    identity["pool"] = pool.digest() if pool is not None else None
    if identity.get("opponent_model") is not None:
        weights = Path(identity["opponent_model"]).with_suffix(".safetensors")
        if not weights.is_file():
            raise VomError(f"opponent model file not found: {weights}")
        identity["opponent_model"] = "sha256:" + hashlib.sha256(weights.read_bytes()).hexdigest()[:16]
    return identity


def identity_changes(then: dict[str, Any], now: dict[str, Any],
                     defaults: dict[str, Any] | None = None) -> dict[str, tuple[Any, Any]]:
    """The identity keys in which ``now`` differs from ``then``, as ``key: (then, now)``. A key
    that ``then`` lacks and ``defaults`` holds (a key added to the config since ``then`` was
    written) counts as that default there: a run made before the key existed ran with it."""
    defaults = defaults or {}

    def before(key: str) -> Any:
        return then[key] if key in then else defaults.get(key)

    return {k: (before(k), now.get(k)) for k in {*then, *now} if before(k) != now.get(k)}


#: every TrainConfig key's default, for checkpoints written before a key existed
TRAIN_DEFAULTS = asdict(TrainConfig())


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` (tensors, numbers, strings, nested dicts) through a temp file, read it back,
    and rename it over the last checkpoint only once it reads back as written."""
    buffer = io.BytesIO()
    torch.save({"format_version": FORMAT_VERSION, **state}, buffer)
    payload = buffer.getvalue()
    data = payload + DIGEST_MARK + hashlib.sha256(payload).digest()

    def write_and_verify(tmp: Path) -> None:
        tmp.write_bytes(data)
        if tmp.read_bytes() != data:  # read back before it replaces the last good one
            raise VomError(f"checkpoint {path} did not read back as written (a failing disk?); the previous "
                           "checkpoint is kept")

    return atomic_write(path, write_and_verify)


def read_checkpoint(path: Path) -> dict[str, Any]:
    """The state in ``path``, once its digest matches; one line naming the file otherwise."""
    data = path.read_bytes()
    payload, mark, digest = data[:-TRAILER], data[-TRAILER:-DIGEST_BYTES], data[-DIGEST_BYTES:]
    if mark != DIGEST_MARK:
        raise VomError(f"{path} is not a vom-torchrl checkpoint of format {FORMAT_VERSION} (no digest): "
                       "it is damaged, cut short or from an older version; start the run again")
    if hashlib.sha256(payload).digest() != digest:
        raise VomError(f"checkpoint {path} is damaged (its contents do not match their digest): restore it from a "
                       "copy or start the run again")
    try:
        return torch.load(io.BytesIO(payload), weights_only=True, map_location="cpu")
    except Exception as err:  # torch raises several types for a damaged or foreign file
        # without torch's advice to load with weights_only=False, which would let the file run code
        raise VomError(f"cannot load checkpoint {path}: {first_line(err, skip='weights_only')}") from None


def load_checkpoint(path: str | Path, identity: dict[str, Any], resumable: tuple[str, ...] = ()) -> dict[str, Any]:
    """Load a checkpoint and refuse one whose run identity differs from ``identity`` in any key but
    ``resumable`` ones; those changes are returned under ``"changes"`` for the caller to apply."""
    path = Path(path)
    if not path.is_file():
        raise VomError(f"checkpoint not found: {path}")
    if path.stat().st_size == 0:
        raise VomError(f"checkpoint {path} is empty (a write that never finished?): resume from a copy or start again")
    state = read_checkpoint(path)
    if not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION or "identity" not in state:
        raise VomError(f"{path} is not a vom-torchrl checkpoint of format {FORMAT_VERSION}")
    changes = identity_changes(state["identity"], identity, TRAIN_DEFAULTS)
    diff = [f"{k}={then!r} (this run: {now!r})" for k, (then, now) in sorted(changes.items()) if k not in resumable]
    if diff:
        raise VomError(f"checkpoint {path} belongs to another run: {', '.join(diff)}; resume with its settings "
                       f"(only {', '.join(resumable) or 'the budget'} may change) or train in another run_dir")
    state["changes"] = {k: v for k, v in changes.items() if k in resumable}
    return state

"""Atomic file writes: a killed run never leaves a half-written file behind."""

from __future__ import annotations

import fcntl
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from vom_torchrl.errors import VomError, first_line


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, fsync it, rename it over ``path``
    and fsync the folder: after a crash ``path`` holds the old contents or the new, never a mix."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)
        _fsync(Path(tmp))
        os.replace(tmp, path)
        _fsync(path.parent)
    except BaseException as err:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise with_filename(err, path) from None
        raise
    return path


def with_filename(err: OSError, path: str | Path) -> OSError:
    """``err``, or where it names no file (a write that fails on an open file: a full disk) the same
    error naming ``path``, so that its one-line message says which file could not be written."""
    return err if err.filename is not None else OSError(err.errno, err.strerror or str(err), str(path))


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_stale_temp_files(folder: str | Path) -> list[Path]:
    """Delete the temp files an interrupted :func:`atomic_write` left in ``folder`` (a SIGKILL during
    a checkpoint write leaves a full-size one); call it while holding the folder's lock."""
    stale = sorted(Path(folder).glob(".*.tmp")) if Path(folder).is_dir() else []
    for tmp in stale:
        tmp.unlink(missing_ok=True)
    return stale


def check_plain_name(name: str, what: str) -> str:
    """``name``, if it can be a file name inside a folder: not empty, no path separator, not ``.``
    or ``..``; else a one-line refusal, so that a name never writes or reads outside its folder."""
    if not isinstance(name, str) or not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise VomError(f"{what} {name!r} is not a plain name (no path separators, not '.' or '..')")
    return name


LOCK = ".lock"


@contextmanager
def folder_lock(folder: str | Path, what: str) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (``what`` names it in messages) for the block.

    The lock is an ``flock`` on ``folder/.lock``, which the kernel releases when its holder exits
    however it exits, so a lock left by a killed process is never stale. A second writer is refused
    in one line naming the holder's pid.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    handle = (folder / LOCK).open("a+")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise VomError(f"{what} {folder} is in use by another process (pid {holder}); wait for it to end "
                           "or stop it") from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        yield
    finally:
        handle.close()


@contextmanager
def waiting_lock(path: str | Path) -> Iterator[None]:
    """Wait for, then hold, an exclusive ``flock`` on ``path`` for the block: for a small shared
    file that writers on several nodes update in turn (unlike :func:`folder_lock`, which refuses a
    second holder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def read_manifest(path: Path, what: str) -> dict[str, Any]:
    """A JSON object from ``path``, or a one-line error naming ``what`` and the damage."""
    if not path.is_file():
        raise VomError(f"{what} file not found: {path}")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise VomError(f"corrupt {what} manifest {path}: {err}") from None
    if not isinstance(manifest, dict):
        raise VomError(f"corrupt {what} manifest {path}: it holds a {type(manifest).__name__}, not an object")
    return manifest


def require_keys(manifest: dict[str, Any], keys: tuple[str, ...], what: str, path: Path) -> None:
    """Refuse, in one line, a manifest that lacks any of ``keys`` (a damaged or foreign file)."""
    missing = [k for k in keys if k not in manifest]
    if missing:
        raise VomError(f"{what} manifest {path} lacks {', '.join(missing)}")


#: a field's JSON type, as ``require_fields`` names it in its refusal
_JSON_NAMES = {str: "a string", int: "an integer", float: "a number", list: "a list", dict: "an object",
               bool: "a boolean"}


def require_fields(manifest: dict[str, Any], fields: dict[str, type | tuple[type, int, int]], what: str,
                   path: Path) -> None:
    """Refuse, in one line naming the field, a manifest that lacks one of ``fields`` or holds a value
    of another type there (a bool is no integer; an int may stand for a number); an ``(int, low,
    high)`` entry also bounds the integer."""
    require_keys(manifest, tuple(fields), what, path)
    for key, rule in fields.items():
        kind, low, high = rule if isinstance(rule, tuple) else (rule, None, None)
        value = manifest[key]
        fits = (isinstance(value, kind) and not (kind is int and isinstance(value, bool))) or (
            kind is float and isinstance(value, int) and not isinstance(value, bool))
        if not fits:
            raise VomError(f"{what} manifest {path}: {key} must be {_JSON_NAMES[kind]}, got {value!r:.60}")
        if low is not None and not low <= value <= high:
            raise VomError(f"{what} manifest {path}: {key} must be in [{low}, {high}], got {value!r:.60}")


def read_manifest_and_tensors(manifest_path: Path, tensors_path: Path,
                              what: str) -> tuple[Any, dict[str, torch.Tensor]]:
    """A JSON manifest and the safetensors file beside it, with one-line errors naming ``what``.

    Neither format can carry code, so reading them executes nothing from the files.
    """
    if not tensors_path.is_file():
        raise VomError(f"{what} file not found: {tensors_path}")
    manifest = read_manifest(manifest_path, what)
    try:
        tensors = load_file(str(tensors_path))
    except (SafetensorError, OSError, ValueError) as err:
        raise VomError(f"corrupt {what} tensors {tensors_path}: {first_line(err)}") from None
    return manifest, tensors

"""Step functions for the executor tests: module-level, so that every engine imports them by name."""

from __future__ import annotations

from pathlib import Path


def write(path: str, text: str) -> str:
    Path(path).write_text(text)
    return text


def boom(message: str) -> None:
    print("about to fail")
    raise ValueError(message)

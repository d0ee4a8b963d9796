"""The optional extras (``pyproject.toml``): each is named up front, before any job starts.

A config that needs an extra this environment lacks is refused while it is checked, in one line
naming the install command (and the way round it where there is one), not by twenty workers each
failing on its import.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from vom_torchrl.errors import VomError


def check_installed(module: str, extra: str, needed_by: str, instead: str = "") -> None:
    """Refuse, in one line, ``needed_by`` when ``module`` is not installed; imports nothing."""
    if importlib.util.find_spec(module) is None:
        raise VomError(f"{needed_by} needs {module}, which is not installed: pip install 'vom-torchrl[{extra}]'"
                       + (f", or {instead}" if instead else ""))


def require(module: str, extra: str, needed_by: str) -> ModuleType:
    """``module`` imported, or one line saying what needs it and which extra installs it."""
    check_installed(module, extra, needed_by)
    try:
        return importlib.import_module(module)
    except ImportError:
        raise VomError(f"{needed_by} needs {module}: pip install 'vom-torchrl[{extra}]'") from None

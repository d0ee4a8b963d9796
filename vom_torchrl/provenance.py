"""Which code made a result: the git commit of the checkout ``vom_torchrl`` was imported from.

Every finished run (``result.json``) and every ``vom run`` folder (``provenance.json``) records it,
so that a table built from committed results can refuse runs made by different code. Beside it they
record the CPU kernels torch ran on: the same seed gives the same numbers only on the same kernels
(a VAE trained on AVX-512 kernels differs from one trained on AVX2 in its last bits, and TOM's
return after it in the second decimal; docs/performance.md).
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import torch

import vom_torchrl

_PACKAGE_DIR = Path(vom_torchrl.__file__).resolve().parent


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(_PACKAGE_DIR), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def code_version() -> dict[str, Any]:
    """The commit (None outside a git checkout, e.g. an installed wheel), whether tracked files
    differed from it, and the package version."""
    commit = _git("rev-parse", "HEAD")
    dirty = None if commit is None else bool(_git("status", "--porcelain", "--untracked-files=no", "--", "."))
    return {"commit": commit, "dirty": dirty, "vom_torchrl": vom_torchrl.__version__}


#: the variables that cap the instruction set of ATen's, MKL's and oneDNN's kernels: set all three
#: to AVX2 to repeat on an AVX-512 CPU a run made on an AVX2 one
KERNEL_CAPS = ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA")


def cpu_kernels() -> dict[str, Any]:
    """The instruction set torch's CPU kernels dispatch to ("AVX2", "AVX512", ...), with the caps
    set in this process's environment."""
    caps = {name: os.environ[name] for name in KERNEL_CAPS if name in os.environ}
    return {"cpu_capability": torch.backends.cpu.get_cpu_capability(), **caps}


def invoked_command() -> str:
    """The command line this process was started with, as ``vom ...`` when it is the CLI."""
    argv = list(sys.argv)
    if argv and Path(argv[0]).name == "vom":
        argv[0] = "vom"
    return shlex.join(argv)

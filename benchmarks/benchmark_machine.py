"""What every benchmark prints of the machine, asks of the command line and writes as its result, in one place."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

import torch
import torchrl

from vom_torchrl.envs.make_env import BACKENDS
from vom_torchrl.errors import VomError, bounded
from vom_torchrl.io import atomic_write_text
from vom_torchrl.provenance import code_version, invoked_command
from vom_torchrl.tasks import TASKS


def machine_prefix(threads: int) -> str:
    """The machine line's start: the CPUs, the torch and torchrl versions and the threads timed."""
    return (f"Machine: {os.cpu_count()} CPUs (os.cpu_count()), torch {torch.__version__}, "
            f"torchrl {torchrl.__version__}, torch threads {threads}")


def write_result(out: Path | None, description: str, rows: list[str], threads: int = 1) -> None:
    """A benchmark's markdown result: the machine, the commit and the command, then ``description``
    and the table ``rows``; printed, and written to ``out`` (a file under ``results/`` that the docs
    include) when given."""
    version = code_version()
    text = "\n".join([
        f"{machine_prefix(threads)}. Commit {version.get('commit')} (dirty: {version.get('dirty')}).",
        f"Command: `python {invoked_command()}`", "", description, "", *rows, ""])
    print(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out, text)


def add_task_arguments(parser: argparse.ArgumentParser, tasks: list[str]) -> None:
    """``--tasks`` (default ``tasks``) and ``--backends`` (default all), checked against the registries."""
    parser.add_argument("--tasks", nargs="+", default=tasks, choices=list(TASKS))
    parser.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=list(BACKENDS))


def script_exit(main: Callable[[], int]) -> int:
    """``main()``'s exit code, with a refusal (``VomError``: a folder that lacks what the script
    reads) printed as one line naming the script, exit code 2, as the ``vom`` commands do."""
    try:
        return main()
    except VomError as err:
        print(f"{Path(sys.argv[0]).name}: error: {bounded(str(err))}", file=sys.stderr)
        return 2

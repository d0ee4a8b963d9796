"""What every benchmark prints of the machine and asks of the command line, in one place."""

from __future__ import annotations

import argparse
import os

import torch
import torchrl

from vom_torchrl.envs.make_env import BACKENDS
from vom_torchrl.tasks import TASKS


def machine_prefix(threads: int) -> str:
    """The machine line's start: the CPUs, the torch and torchrl versions and the threads timed."""
    return (f"Machine: {os.cpu_count()} CPUs (os.cpu_count()), torch {torch.__version__}, "
            f"torchrl {torchrl.__version__}, torch threads {threads}")


def add_task_arguments(parser: argparse.ArgumentParser, tasks: list[str]) -> None:
    """``--tasks`` (default ``tasks``) and ``--backends`` (default all), checked against the registries."""
    parser.add_argument("--tasks", nargs="+", default=tasks, choices=list(TASKS))
    parser.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=list(BACKENDS))

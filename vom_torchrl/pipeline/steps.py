"""One job of the pipeline as a value any executor can run: a module-level function, its
arguments, the jobs it needs first, and the CPUs it declares.

A step runs through :func:`run_step` wherever it runs (a local worker process, a Ray task, a SLURM
job): it imports the user's modules, runs at its declared thread count, writes everything it
prints to its own log in the run folder, and returns a :class:`StepOutcome` instead of raising, so
that an executor only has to move values, and a failure reaches the driver with its log on every
engine alike. Its outputs are files in the run folder, which stays the single record: a step
finished on one executor is reused on resume by any other.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vom_torchrl.errors import VomError, first_line


@dataclass(frozen=True)
class Step:
    """A job of the pipeline graph, named by ``key`` (unique in a graph: its output's path)."""

    key: str
    stage: str  # the stage it belongs to, for the report's wall-clock table
    fn: Callable[..., Any]  # module-level, so that it pickles by reference
    args: tuple = ()
    needs: tuple[str, ...] = ()  # keys of the steps that must have finished first
    cpus: int = 1  # declared to the engine; also the step's torch thread count
    log: str | None = None  # where the step's output goes; None: the driver's stderr
    frames: int = 0  # a training step's budget, for the progress bar
    run_dir: str | None = None  # a training step's folder, whose metrics.csv shows its progress


@dataclass(frozen=True)
class StepOutcome:
    key: str
    ok: bool
    value: Any = None
    error: str = ""  # one line: what failed
    log: str | None = None
    seconds: float = 0.0
    started: float = 0.0  # time.time() at the start, for the stages' wall clock


class StepFailed(VomError):
    """Steps that failed: each cause said once, with the jobs it failed and the first one's log
    (twenty jobs failing on one missing extra make one line, not twenty)."""

    def __init__(self, failed: list[StepOutcome]) -> None:
        causes: dict[str, list[StepOutcome]] = {}
        for outcome in failed:
            causes.setdefault(outcome.error, []).append(outcome)
        lines = []
        for error, outcomes in causes.items():
            first = outcomes[0]
            log = f" (log: {first.log})" if first.log else ""
            if len(outcomes) == 1:
                lines.append(f"{first.key}: {error}{log}")
            else:
                logged = f"; log: {first.log}" if first.log else ""
                lines.append(f"{error}: {len(outcomes)} jobs ({first.key} and {len(outcomes) - 1} more{logged})")
        super().__init__(f"{len(failed)} job(s) failed; the others' results are kept: " + "; ".join(lines))
        self.failed = failed


def run_step(step: Step, imports: list[str], needed: Mapping[str, StepOutcome] | None = None) -> StepOutcome:
    """Run ``step`` here and say how it went. ``needed`` holds the outcomes of ``step.needs``
    where the engine passes them (Ray, as object dependencies); a failed one fails this step
    without running it, so that a failure reaches every step downstream of it."""
    started = time.time()
    broken = [o.key for o in (needed or {}).values() if not o.ok]
    if broken:
        return StepOutcome(step.key, False, error=f"not run: {', '.join(broken)} failed", started=started)
    try:
        with _logged_to(step.log):
            import torch

            from vom_torchrl.config import import_modules

            import_modules(imports)
            torch.set_num_threads(step.cpus)
            try:
                value = step.fn(*step.args)
            except Exception as err:
                traceback.print_exc()
                return StepOutcome(step.key, False, error=_message(err), log=step.log,
                                   seconds=time.time() - started, started=started)
    except OSError as err:  # the log itself could not be opened
        return StepOutcome(step.key, False, error=f"{err.filename}: {err.strerror or err}", started=started)
    return StepOutcome(step.key, True, value, log=step.log, seconds=time.time() - started, started=started)


def _message(err: Exception) -> str:
    return str(err) if isinstance(err, VomError) else f"{type(err).__name__}: {first_line(err)}"


@contextmanager
def _logged_to(log: str | None) -> Iterator[None]:
    """Send this process's output (the C libraries', file descriptors 1 and 2, and Python's
    ``sys.stdout`` and ``sys.stderr``, which need not write to those, e.g. under a test runner's
    capture) to the end of ``log`` for the duration, then give it back: an engine's worker, or the
    process of a sweep trial, may run other steps."""
    if log is None:
        yield
        return
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(log, "ab", buffering=0) as target, open(target.fileno(), "w", buffering=1, closefd=False) as text:
        os.dup2(target.fileno(), 1)
        os.dup2(target.fileno(), 2)
        try:
            with redirect_stdout(text), redirect_stderr(text):
                yield
        finally:
            for stream in (text, sys.stdout, sys.stderr):  # and the streams a logging handler may hold
                stream.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


@dataclass
class GraphResult:
    """Every step's outcome, by key, and the wall clock each stage spanned (first start to last end)."""

    outcomes: dict[str, StepOutcome] = field(default_factory=dict)

    def failed(self) -> list[StepOutcome]:
        return [o for o in self.outcomes.values() if not o.ok]

    def value(self, key: str) -> Any:
        return self.outcomes[key].value

    def stage_seconds(self, steps: list[Step]) -> dict[str, float]:
        spans: dict[str, tuple[float, float]] = {}
        for step in steps:
            o = self.outcomes[step.key]
            low, high = spans.get(step.stage, (o.started, o.started + o.seconds))
            spans[step.stage] = (min(low, o.started), max(high, o.started + o.seconds))
        return {stage: high - low for stage, (low, high) in spans.items()}


def check_graph(steps: list[Step]) -> None:
    """Refuse a graph with a repeated key, or a step needing one that does not come before it (so
    that no graph has a cycle); a bug in whoever built it, found before a job runs."""
    seen: set[str] = set()
    for step in steps:
        if step.key in seen:
            raise VomError(f"two jobs would write one output: {step.key}")
        missing = [n for n in step.needs if n not in seen]
        if missing:
            raise VomError(f"job {step.key} needs {', '.join(missing)}, which no earlier job makes")
        seen.add(step.key)


def timed(stages: dict[str, float], name: str, work: Callable[[], Any]) -> Any:
    """Run one piece of the driver's own work and add its wall clock to ``stages``."""
    started = time.perf_counter()
    out = work()
    stages[name] = stages.get(name, 0.0) + time.perf_counter() - started
    return out

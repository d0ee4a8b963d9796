"""The executor interface and the scheduling loop the polling executors share.

An executor runs a graph of :class:`~vom_torchrl.pipeline.steps.Step` values: a step starts once
the steps it needs have finished, at most ``jobs`` at a time where the engine does not schedule by
itself. A step that fails does not stop the others: every step that does not depend on it still
runs, so that on a cluster one bad job costs only its own part of the graph, and the driver reports
the failures together, each with its log.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, cast

from tqdm import tqdm

from vom_torchrl.config import COUNT, Interval
from vom_torchrl.errors import VomError
from vom_torchrl.pipeline.steps import GraphResult, Step, StepOutcome, check_graph, run_step
from vom_torchrl.registry import Registry


@dataclass
class SlurmSettings:
    """``executor: slurm``: what each job asks SLURM for (submitit's parameters)."""

    partition: str | None = None  # None: the cluster's default partition
    time_min: int = 180  # the wall-clock limit of one job; a job cut off resumes from its checkpoint
    cpus_per_job: int = 1  # every job trains at one thread: more helps only a hyperthreaded node
    mem_gb: int | None = None  # None: the partition's default
    folder: str | None = None  # submitit's own files (job scripts, pickles, logs); None: OUT/submitit
    cluster: str | None = None  # None: SLURM (submitit finds sbatch); local: submitit's local executor
    # sbatch options submitit has no key of its own for, e.g. {account: proj1, qos: low, constraint: avx2}
    additional_parameters: dict[str, Any] = field(default_factory=dict)
    # vom sweep: the array tasks (or Optuna workers) running at once; None: jobs
    array_parallelism: int | None = None
    # vom sweep: the longest job array submitted at once, a bigger grid is several arrays; None: the
    # cluster's MaxArraySize (scontrol show config), 1001 (SLURM's default) where it cannot be read
    max_array_size: int | None = None

    limits: ClassVar[dict[str, Interval]] = {"time_min": COUNT, "cpus_per_job": COUNT, "mem_gb": COUNT,
                                            "array_parallelism": COUNT, "max_array_size": Interval(2)}

    def check(self) -> None:
        if self.cluster not in (None, "slurm", "local", "debug"):
            raise VomError(f"cluster must be null, slurm, local or debug, got {self.cluster!r}")


@dataclass
class ExecutorSettings:
    """What every executor may read: a job config's keys of the same names, with no defaults of
    its own (the config's are the only ones; :func:`executor_settings` makes it from one)."""

    name: str
    jobs: int  # local: worker processes; slurm: jobs queued at once; ray: the cluster decides
    ray_address: str | None
    slurm: SlurmSettings
    folder: Path  # the run (or sweep) folder, for an executor's own files
    progress: bool


class ExecutorKeys(Protocol):
    """The keys of a job's config that say where its steps run: ``PipelineConfig`` and
    ``CrossPlayConfig`` both hold them, under these names."""

    executor: str
    jobs: int
    ray_address: str | None
    slurm: SlurmSettings
    progress: bool


def executor_settings(config: ExecutorKeys, folder: Path) -> ExecutorSettings:
    """``config``'s executor keys, for an executor keeping its own files under ``folder``."""
    return ExecutorSettings(config.executor, config.jobs, config.ray_address, config.slurm, folder, config.progress)


class Executor(ABC):
    """Runs a step graph; one subclass per engine."""

    def __init__(self, settings: ExecutorSettings) -> None:
        self.settings = settings

    def check(self) -> None:
        """Refuse, in one line, an engine that is not installed, before any job."""

    @abstractmethod
    def run(self, steps: Sequence[Step], imports: list[str]) -> GraphResult:
        """Every step, each once its needs are done; the outcomes by key."""


class PollingExecutor(Executor):
    """An engine driven from here: a step is submitted once its needs are done, at most ``jobs``
    in flight; subclasses say how one job is started, waited for and stopped."""

    def run(self, steps: Sequence[Step], imports: list[str]) -> GraphResult:
        steps = list(steps)
        check_graph(steps)
        result = GraphResult()
        pending = list(steps)
        running: dict[Any, Step] = {}
        bar = Progress(steps, self.settings.progress)
        try:
            while pending or running:
                for step in [s for s in pending if all(n in result.outcomes for n in s.needs)]:
                    needed = {n: result.outcomes[n] for n in step.needs}
                    if not all(o.ok for o in needed.values()):  # fails at once, without a worker
                        pending.remove(step)
                        result.outcomes[step.key] = run_step(step, imports, needed)
                    elif len(running) < self.settings.jobs:
                        pending.remove(step)
                        running[self.submit(step, imports)] = step
                for handle in self.wait(list(running), timeout=2.0):
                    step = running.pop(handle)
                    result.outcomes[step.key] = self.outcome(handle, step)
                    bar.finished(result.outcomes[step.key])
                bar.show(running.values())
        except BaseException:
            # an error, Ctrl-C or SIGTERM: stop every job in flight now (each keeps its last
            # checkpoint) instead of waiting for it, and let none start
            self.cancel(list(running))
            raise
        finally:
            bar.close()
            self.close()
        return result

    @abstractmethod
    def submit(self, step: Step, imports: list[str]) -> Any:
        """Start ``run_step(step, imports)`` on the engine; a handle to wait on."""

    @abstractmethod
    def wait(self, handles: list[Any], timeout: float) -> list[Any]:
        """The handles that finished, waiting up to ``timeout`` seconds for one."""

    @abstractmethod
    def outcome(self, handle: Any, step: Step) -> StepOutcome:
        """The finished job's outcome; an engine's own failure (a worker killed) as a failed one."""

    @abstractmethod
    def cancel(self, handles: list[Any]) -> None:
        """Stop these jobs now."""

    def close(self) -> None:
        """Free what :meth:`run` started."""


#: the live progress bar reads at most POLL_FILES running jobs' metrics every POLL_S seconds
POLL_S = 5.0
POLL_FILES = 32


class Progress:
    """One bar over the frames of every training step (the live ones read from their metrics.csv),
    the other steps counted as they finish.

    Reading the live runs costs file reads on a shared file system, so it is rate-limited
    independently of the number of jobs: at most :data:`POLL_FILES` files every :data:`POLL_S`
    seconds, in turn; with ``progress=false`` nothing is read at all."""

    def __init__(self, steps: list[Step], enabled: bool) -> None:
        self.enabled = enabled
        self.total = sum(s.frames for s in steps)
        self.jobs, self.done_jobs, self.done_frames = len(steps), 0, 0
        self.bar = tqdm(total=self.total or self.jobs, unit="frame" if self.total else "job", desc="jobs",
                        disable=not enabled)
        self.frames_of = {s.key: s.frames for s in steps}
        self.live: dict[str, int] = {}  # a running step's frames, as last read
        self.polled, self.turn = -math.inf, 0

    def finished(self, outcome: StepOutcome) -> None:
        self.done_jobs += 1
        self.done_frames += self.frames_of[outcome.key]
        self.live.pop(outcome.key, None)
        if self.enabled:
            self.bar.set_postfix_str(f"{self.done_jobs}/{self.jobs} jobs, last {Path(outcome.key).name}"
                                     + ("" if outcome.ok else " FAILED"))

    def show(self, running: Iterable[Step]) -> None:
        if not self.enabled:
            return
        if self.total:
            live = [s for s in running if s.run_dir]
            if live and time.monotonic() - self.polled >= POLL_S:
                self.polled = time.monotonic()
                for i in range(min(POLL_FILES, len(live))):
                    step = live[(self.turn + i) % len(live)]
                    self.live[step.key] = min(frames_logged(cast(str, step.run_dir)), step.frames)
                self.turn += POLL_FILES
            self.bar.n = self.done_frames + sum(self.live.get(s.key, 0) for s in live)
        else:
            self.bar.n = self.done_jobs
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def frames_logged(run_dir: str) -> int:
    """The frame count of the last row a running training step logged (its metrics.csv is append-only)."""
    path = Path(run_dir) / "metrics.csv"
    try:
        with path.open("rb") as f:
            f.seek(max(0, path.stat().st_size - 256))
            last = f.read().decode(errors="ignore").strip().splitlines()[-1]
        return int(last.split(",", 1)[0])
    except (OSError, IndexError, ValueError):
        return 0


#: executor name -> class
EXECUTORS: Registry[type[Executor]] = Registry("executor")


def make_executor(settings: ExecutorSettings) -> Executor:
    """The executor ``settings.name`` names, its engine checked for before anything runs."""
    cls = EXECUTORS.lookup(settings.name)
    executor = cls(settings)
    executor.check()
    return executor

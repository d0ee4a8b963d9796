"""``executor: local``: worker processes on this machine, ``jobs`` at a time (no new dependency)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from vom_torchrl.errors import first_line
from vom_torchrl.pipeline.executors.base import EXECUTORS, ExecutorSettings, PollingExecutor
from vom_torchrl.pipeline.steps import Step, StepOutcome, run_step

# Stopped workers leave the pool's queue semaphores to multiprocessing's resource tracker, which
# frees them and would print a warning under the one-line interruption message. The tracker takes
# its warning filters from these options when it starts (with the first lock of the process, which
# may be a progress bar's), so they are set on import, before any.
_QUIET_TRACKER = "ignore::UserWarning:multiprocessing.resource_tracker"
if _QUIET_TRACKER not in sys.warnoptions:
    sys.warnoptions.append(_QUIET_TRACKER)


@EXECUTORS.register("local")
class LocalExecutor(PollingExecutor):
    """Each step in a fresh (spawned) interpreter of a process pool: no forked torch state, and a
    worker that outlives the pipeline is impossible (see :func:`_die_with_parent`)."""

    def __init__(self, settings: ExecutorSettings) -> None:
        super().__init__(settings)
        self._pool: ProcessPoolExecutor | None = None

    def _workers(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.settings.jobs,
                                             mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_die_with_parent, initargs=(os.getpid(),))
        return self._pool

    def submit(self, step: Step, imports: list[str]) -> Future:
        return self._workers().submit(run_step, step, imports)

    def wait(self, handles: list[Any], timeout: float) -> list[Any]:
        done, _ = wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        return list(done)

    def outcome(self, handle: Future, step: Step) -> StepOutcome:
        try:
            return handle.result()
        except BrokenProcessPool as err:  # a worker was killed (out of memory, a signal): start a new pool
            self._pool = None
            return StepOutcome(step.key, False, error=f"its worker process died ({first_line(err)})", log=step.log)

    def cancel(self, handles: list[Any]) -> None:
        if self._pool is None:
            return
        for process in list(getattr(self._pool, "_processes", {}).values()):
            process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _die_with_parent(parent: int) -> None:
    """A worker's initializer: it ends with the pipeline. Ctrl-C is the parent's to handle (it
    stops the workers), and on Linux the kernel sends SIGTERM to the worker if the parent dies
    however it dies, SIGKILL included, so that no orphan trains on and writes into the folder."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before the watch was set
        os._exit(1)

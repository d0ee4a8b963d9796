"""``executor: local``: worker processes on this machine, ``jobs`` at a time (no new dependency)."""

from __future__ import annotations

import multiprocessing
import os
import select
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, ClassVar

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
    """Each step in a worker of a process pool, forked from a server process that has imported the
    library and done nothing else (``forkserver``): no forked torch state (no computation, no
    torch thread; the one other thread is numpy's OpenBLAS pool, which OpenBLAS rebuilds after a
    fork), without paying the library's import (seconds) in every worker of every pipeline; a
    worker that outlives the pipeline is impossible (see :func:`_die_with_parent`).

    The server starts with the first pool of the driver process and serves every later one; it
    copies the driver's environment variables then (later changes do not reach the workers),
    while each worker takes the driver's current ``sys.path`` and working folder.
    ``start_method = "spawn"`` in a subclass gives every worker a fresh interpreter instead
    (``benchmarks/pipeline_workers.py`` times the two)."""

    start_method: ClassVar[str] = "forkserver"

    def __init__(self, settings: ExecutorSettings) -> None:
        super().__init__(settings)
        self._pool: ProcessPoolExecutor | None = None

    def _workers(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.settings.jobs,
                                             mp_context=_context(self.start_method),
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


#: what the fork server imports once, before it forks any worker: the steps' runner and the stages it runs
_PRELOAD = ["vom_torchrl.pipeline.steps", "vom_torchrl.pipeline.stages"]


def _context(method: str) -> multiprocessing.context.BaseContext:
    context = multiprocessing.get_context(method)
    if method == "forkserver":
        context.set_forkserver_preload(_PRELOAD)
    return context


def _die_with_parent(driver: int) -> None:
    """A worker's initializer: it ends with the pipeline. Ctrl-C is the driver's to handle (it
    stops the workers). A thread of the worker waits for the driver to exit, however it exits
    (SIGKILL included), and then ends the worker as SIGTERM would, so that no orphan trains on and
    writes into the folder. The wait is on the driver itself: the worker's parent is the fork
    server, which outlives the driver while any worker holds its end of the server's pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_end_with, args=(driver,), name="vom-driver-watch", daemon=True).start()


def _end_with(driver: int) -> None:
    """Return only to end this process, once ``driver`` has exited: at once on Linux (a pidfd turns
    readable when its process exits), within a second elsewhere."""
    try:
        watch = os.pidfd_open(driver)
    except (AttributeError, OSError):  # no pidfd (not Linux), or the driver has already exited
        while _alive(driver):
            time.sleep(1.0)
    else:
        select.select([watch], [], [])
    os.kill(os.getpid(), signal.SIGTERM)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, under another user
        return True
    return True

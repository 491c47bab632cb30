"""Worker processes for a pipeline's stages and a local study's trials: one single-process
pool per job.

One pool of ``jobs`` processes would reuse its workers just as well, but a worker killed from
outside (SIGKILL, the out-of-memory killer) breaks a ``ProcessPoolExecutor`` whole: every
task running in it is failed and its other workers are terminated. With a pool per job, the
killed worker's task alone fails, the tasks beside it go on, and the broken pool is replaced
by a fresh one for the tasks still to come.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

Result = TypeVar("Result")

WORKER_DIED = (
    "its worker process died (killed by a signal, such as the out-of-memory killer's SIGKILL, "
    "or crashed); a rerun resumes it from its last checkpoint"
)


def worker_died(future: Future[Any]) -> bool:
    """Whether ``future``'s task ended because its worker process died."""
    return isinstance(future.exception(), BrokenProcessPool)


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while worker processes are started (in the main thread): a Ctrl-C in
    the seconds a new worker spends importing torch and MLflow would end it inside an import,
    a traceback and a dead pool. The worker inherits that and keeps it (``ignore_interrupts``
    in its initializer, for a worker started from another thread) outside its stages' own
    code (``interruptible``); the pipeline, told by its own handler, stops it through the
    stop event meanwhile."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def ignore_interrupts() -> None:
    """In a worker: Ctrl-C ignored (the pipeline stops it through the stop event)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """In a worker, around a stage's own code: Ctrl-C raises KeyboardInterrupt there (the
    stage stops at once, keeping its checkpoint) and is ignored again after it. Outside (the
    next task's unpickling, which imports its code; publishing a result) it would kill the
    worker mid-import."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        ignore_interrupts()


class WorkerPools:
    """``jobs`` pools of one worker process each, made by ``make_pool``; a task is handed to
    an idle one (its worker, once started, runs one task after another)."""

    def __init__(self, jobs: int, make_pool: Callable[[], ProcessPoolExecutor]) -> None:
        self._make_pool = make_pool
        self._idle = [make_pool() for _ in range(jobs)]
        self._busy: dict[Future[Any], ProcessPoolExecutor] = {}
        self._pids: dict[ProcessPoolExecutor, Future[int]] = {}

    @property
    def idle(self) -> int:
        return len(self._idle)

    def submit(self, task: Callable[..., Result], *args: Any) -> Future[Result]:
        pool = self._idle.pop(0)
        with sigint_ignored():  # the worker it may start inherits that, until it is set up
            if pool not in self._pids:  # the first thing its worker does: say who it is
                self._pids[pool] = pool.submit(os.getpid)
            future = pool.submit(task, *args)
        self._busy[future] = pool
        return future

    def release(self, future: Future[Any]) -> int | None:
        """``future``'s pool is idle again, a fresh one if its worker died; returns the dead
        worker's process id (None if it lives, or died before it said)."""
        pool = self._busy.pop(future)
        if not worker_died(future):
            self._idle.append(pool)
            return None
        said = self._pids.pop(pool)
        pool.shutdown(wait=True)  # reaps the dead worker: its pid is then free
        self._idle.append(self._make_pool())
        return None if worker_died(said) else said.result()

    def shutdown(self) -> None:
        """Waits for every worker to end."""
        for pool in [*self._idle, *self._busy.values()]:
            pool.shutdown(wait=True)

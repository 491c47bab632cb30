"""The worker processes a pipeline runs its stages in: one single-process pool per job.

One pool of ``jobs`` processes would reuse its workers just as well, but a worker killed from
outside (SIGKILL, the out-of-memory killer) breaks a ``ProcessPoolExecutor`` whole: every
stage running in it is failed and its other workers are terminated. With a pool per job, the
killed worker's stage alone fails, the stages beside it go on, and the broken pool is replaced
by a fresh one for the stages still to come.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from workbench.pipeline.worker import StageJob, StageOutcome, execute_stage

WORKER_DIED = (
    "its worker process died (killed by a signal: SIGKILL, the out-of-memory killer); "
    "a rerun resumes it from its last checkpoint"
)


def worker_died(future: Future[StageOutcome]) -> bool:
    """Whether ``future``'s stage ended because its worker process died."""
    return isinstance(future.exception(), BrokenProcessPool)


class StagePools:
    """``jobs`` pools of one worker process each, made by ``make_pool``; a stage is handed
    to an idle one (its worker, once started, runs one stage after another)."""

    def __init__(self, jobs: int, make_pool: Callable[[], ProcessPoolExecutor]) -> None:
        self._make_pool = make_pool
        self._idle = [make_pool() for _ in range(jobs)]
        self._busy: dict[Future[StageOutcome], ProcessPoolExecutor] = {}

    @property
    def idle(self) -> int:
        return len(self._idle)

    def submit(self, job: StageJob) -> Future[StageOutcome]:
        pool = self._idle.pop(0)
        future = pool.submit(execute_stage, job)
        self._busy[future] = pool
        return future

    def release(self, future: Future[StageOutcome]) -> None:
        """``future``'s pool is idle again (a fresh one if its worker died)."""
        pool = self._busy.pop(future)
        if worker_died(future):
            pool.shutdown(wait=False)
            pool = self._make_pool()
        self._idle.append(pool)

    def shutdown(self) -> None:
        """Waits for every worker to end."""
        for pool in [*self._idle, *self._busy.values()]:
            pool.shutdown(wait=True)

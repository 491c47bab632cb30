"""Schedules a stage graph: reuses finished stages, resumes interrupted ones, runs independent
stages in parallel worker processes, and tracks it all under one MLflow parent run."""

from __future__ import annotations

import contextlib
import heapq
import multiprocessing
import os
import queue
import signal
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from functools import partial
from graphlib import CycleError, TopologicalSorter
from typing import TYPE_CHECKING, Any

from rich.console import Console

from workbench.config import stable_hash
from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.preflight import check_memory
from workbench.pipeline.progress import PipelineProgress
from workbench.pipeline.stage import CHECKPOINT_FILE, Stage
from workbench.pipeline.worker import (
    StageJob,
    StageOutcome,
    execute_stage,
    init_worker,
    record_reuse,
)
from workbench.pipeline.worker_pools import WORKER_DIED, WorkerPools, worker_died
from workbench.tracking import (
    KIND_TAG,
    NO_OP_TAG,
    PIPELINE_KIND,
    REUSED_COUNT_TAG,
    Tracker,
)

if TYPE_CHECKING:
    from multiprocessing.synchronize import Event

COMPLETED = ("finished", "reused", "not needed")
REUSED_FILE = "reused.json"  # on the parent run: reused stage -> identity, producing run

ProgressWatcher = Callable[[str, Mapping[str, Any]], bool]
"""Sees every progress event (stage name, fields) of the running stages; returning False
stops the pipeline: running stages stop at their next logged step, queued ones are skipped."""


@dataclass
class PipelineResult:
    run_id: str
    outcomes: dict[str, StageOutcome]
    stopped: bool = False

    @property
    def incomplete(self) -> list[str]:
        """Stages that neither finished nor were reused."""
        return [name for name, o in self.outcomes.items() if o.status not in COMPLETED]

    @property
    def ok(self) -> bool:
        return not self.incomplete

    @property
    def cluster_seconds(self) -> dict[str, float]:
        """What a cluster added around the stages it ran, summed by step (``cluster/STEP_s``,
        logged to the pipeline's run), with ``cluster/stages``; empty without a cluster."""
        ran = [o for o in self.outcomes.values() if o.cluster_s]
        totals: dict[str, float] = {}
        for outcome in ran:
            for step, seconds in outcome.cluster_s.items():
                key = f"cluster/{step.replace(' ', '_')}_s"
                totals[key] = totals.get(key, 0.0) + seconds
        return {**totals, "cluster/stages": float(len(ran))} if ran else {}


def per_stage_cluster_seconds(totals: Mapping[str, float]) -> dict[str, float]:
    """``cluster_seconds``' totals (or the pipeline run's ``cluster/*`` metrics) as the mean
    seconds a stage spent in each step, by the step's name (``scratch store``)."""
    stages = totals["cluster/stages"]
    return {
        key.removeprefix("cluster/").removesuffix("_s").replace("_", " "): seconds / stages
        for key, seconds in totals.items()
        if key.startswith("cluster/") and key != "cluster/stages"
    }


def stage_order(stages: Sequence[Stage]) -> list[Stage]:
    """Stages in dependency order; a duplicate name, an unknown need or a cycle is an input
    error, reported before anything runs."""
    by_name: dict[str, Stage] = {}
    for stage in stages:
        if stage.name in by_name:
            raise WorkbenchInputError(f"two stages are named '{stage.name}'")
        by_name[stage.name] = stage
    for stage in stages:
        for need in stage.needs:
            if need not in by_name:
                raise WorkbenchInputError(
                    f"stage '{stage.name}' needs '{need}', which is not in the pipeline"
                )
    index = {stage.name: i for i, stage in enumerate(stages)}
    sorter = TopologicalSorter({s.name: s.needs for s in stages})
    try:
        sorter.prepare()
    except CycleError as error:
        raise WorkbenchInputError(
            f"stage graph has a cycle: {' -> '.join(error.args[1])}"
        ) from None
    # among the stages whose needs are met, the one listed first: the profile's order (its
    # grids' tasks and methods as written), not the sorter's
    order: list[Stage] = []
    ready: list[tuple[int, str]] = []
    while sorter.is_active():
        for name in sorter.get_ready():
            heapq.heappush(ready, (index[name], name))
        _, name = heapq.heappop(ready)
        order.append(by_name[name])
        sorter.done(name)
    return order


def stage_identities(ordered: Sequence[Stage]) -> dict[str, str]:
    identities: dict[str, str] = {}
    for stage in ordered:
        identities[stage.name] = stage.identity({n: identities[n] for n in stage.needs})
    return identities


def unneeded_stages(ordered: Sequence[Stage], finished: set[str]) -> set[str]:
    """Unfinished stages whose results nothing left to run reads: every stage that needs one
    is finished, or is itself not needed. Such a stage is not run (a skill library imported
    without its outcome records needs no collection while its fitted models are cached)."""
    users: dict[str, list[str]] = {stage.name: [] for stage in ordered}
    for stage in ordered:
        for need in stage.needs:
            users[need].append(stage.name)
    unneeded: set[str] = set()
    for stage in reversed(ordered):
        dependents = users[stage.name]
        if (
            stage.name not in finished
            and dependents
            and all(user in finished or user in unneeded for user in dependents)
        ):
            unneeded.add(stage.name)
    return unneeded


def finished_stages(
    ordered: Sequence[Stage], identities: Mapping[str, str], home: Home
) -> set[str]:
    return {s.name for s in ordered if StageFolder(home.stages, identities[s.name]).is_finished()}


def run_pipeline(
    stages: Sequence[Stage],
    *,
    home: Home,
    experiment: str,
    config: Mapping[str, Any],
    jobs: int = 1,
    console: Console | None = None,
    tags: Mapping[str, str] | None = None,
    run_name: str | None = None,
    parent_run_id: str | None = None,
    watch: ProgressWatcher | None = None,
    ray_address: str | None = None,
) -> PipelineResult:
    """Run every stage of the graph that has not already finished under the same identity:
    in ``jobs`` local worker processes, or with ``ray_address`` as tasks on that Ray cluster
    (``ray_executor``).

    The pipeline's MLflow run is named ``run_name`` (default: the experiment) and nested under
    ``parent_run_id`` when given (an Optuna trial under its study's run)."""
    if jobs < 1:
        raise WorkbenchInputError(f"--jobs must be at least 1, got {jobs}")
    ordered = stage_order(stages)
    identities = stage_identities(ordered)
    check_memory([(stage.name, stage.config) for stage in ordered], jobs)
    if ray_address is not None:
        from workbench.pipeline.ray_executor import connect

        connect(ray_address)
    home.create()
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    experiment_id = tracker.experiment(experiment)
    tracker.close_abandoned_runs(experiment_id)
    finished = finished_stages(ordered, identities, home)
    name = run_name or experiment
    # a cached no-op records its reuse on the last no-op of the same invocation, if any
    no_op = len(finished | unneeded_stages(ordered, finished)) == len(ordered)
    # what makes two invocations the same one: their run's name, config and parent
    digest = stable_hash([name, config, parent_run_id]) if no_op else None
    parent = tracker.finished_run_tagged(experiment_id, NO_OP_TAG, digest) if digest else None
    fresh = parent is None
    if parent is None:
        tags = {KIND_TAG: PIPELINE_KIND, **({NO_OP_TAG: digest} if digest else {}), **(tags or {})}
        parent = tracker.start_run(experiment_id, name, tags=tags, parent_run_id=parent_run_id)
        tracker.log_params(parent, config)
        tracker.log_dict(parent, dict(config), "config.yaml")

    cluster_experiment = experiment if ray_address is not None else None
    scheduler = _Scheduler(
        ordered,
        identities,
        finished,
        home,
        tracker,
        experiment_id,
        parent,
        jobs,
        watch,
        cluster_experiment,
    )
    try:
        with PipelineProgress([s.name for s in ordered], console, jobs) as progress:
            outcomes = scheduler.run(progress)
    except KeyboardInterrupt:
        if fresh and not tracker.child_runs(experiment_id, parent):
            tracker.delete(parent)  # interrupted before any stage began: nothing to keep
        elif fresh:  # a reused no-op's run keeps its status
            tracker.finish(parent, status="KILLED", error="interrupted")
        raise
    reused = {
        name: {"identity": o.identity, "run_id": o.run_id}
        for name, o in outcomes.items()
        if o.status == "reused"
    }
    if reused:
        tracker.set_tags(parent, {REUSED_COUNT_TAG: len(reused)})
        tracker.log_dict(parent, reused, REUSED_FILE)
    result = PipelineResult(parent, outcomes, scheduler.stopped)
    if result.cluster_seconds:
        tracker.log_metrics(parent, result.cluster_seconds, 0)
    if result.stopped:
        tracker.finish(parent, status="KILLED", error="stopped by its watcher")
    elif result.incomplete:
        error = f"stages not completed: {', '.join(result.incomplete)}"
        tracker.finish(parent, status="FAILED", error=error)
    else:
        tracker.finish(parent)
    return result


@contextlib.contextmanager
def interrupt_stops(stop: Event) -> Iterator[None]:
    """While running, SIGINT sets ``stop`` instead of raising KeyboardInterrupt wherever the
    main thread happens to be (inside MLflow's or the pool's code it could be swallowed, or
    leave a stage running): running stages stop at their next logged step, keeping their
    checkpoints, queued ones never start, and the scheduler raises KeyboardInterrupt once all
    have ended. Ctrl-C in a terminal reaches the workers too, which stop at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _Scheduler:
    """Starts each stage as soon as all it needs has finished and a worker is idle; stages
    downstream of a failure are skipped, their siblings go on."""

    def __init__(
        self,
        ordered: list[Stage],
        identities: dict[str, str],
        finished: set[str],
        home: Home,
        tracker: Tracker,
        experiment_id: str,
        parent_run_id: str,
        jobs: int,
        watch: ProgressWatcher | None = None,
        cluster_experiment: str | None = None,
    ) -> None:
        self.ordered = ordered
        self.identities = identities
        self.finished = finished  # before the run began
        self.home = home
        self.tracker = tracker
        self.experiment_id = experiment_id
        self.parent_run_id = parent_run_id
        self.jobs = jobs
        self.watch = watch
        self.outcomes: dict[str, StageOutcome] = {}
        self.run_ids: dict[str, str] = {}  # of the running stages, from their start events
        self.stopped = False
        self.cluster_experiment = cluster_experiment
        """Set: the stages run on the Ray cluster joined, imported into this experiment."""
        self.pools: Any = None

    def job(self, stage: Stage) -> StageJob:
        return StageJob(
            stage=stage,
            identity=self.identities[stage.name],
            inputs={n: self.home.stages / self.identities[n] for n in stage.needs},
            stages_root=self.home.stages,
            tracking_uri=self.home.tracking_uri,
            artifact_root=self.home.artifact_root,
            experiment_id=self.experiment_id,
            parent_run_id=self.parent_run_id,
        )

    def run(self, progress: PipelineProgress) -> dict[str, StageOutcome]:
        context = multiprocessing.get_context("spawn")
        events = context.Queue()
        self.stop = context.Event()
        pending: dict[Future[StageOutcome], str] = {}
        unneeded = unneeded_stages(self.ordered, self.finished)
        for name in unneeded:
            self.outcomes[name] = StageOutcome(name, "not needed", self.identities[name])
            progress.set_status(name, "not needed", "every stage that reads it is cached")
        waiting = [stage for stage in self.ordered if stage.name not in unneeded]
        make_pool = partial(
            ProcessPoolExecutor,
            max_workers=1,
            mp_context=context,
            initializer=init_worker,
            initargs=(events, 1, os.getpid(), self.stop),
        )
        if self.cluster_experiment is not None:
            from workbench.pipeline.ray_executor import RayPools

            local = WorkerPools(2, make_pool)  # the stages that read the home: here
            pools: Any = RayPools(self.home, self.cluster_experiment, self.parent_run_id, local)
            sources = [events, pools.events]
        else:
            pools = WorkerPools(self.jobs, make_pool)
            sources = [events]
        self.pools = pools
        try:
            with interrupt_stops(self.stop):
                while waiting or pending:
                    if self.stop.is_set():  # stopped by the watcher or interrupted
                        waiting = self._skip_all(waiting, progress)
                        if self.cluster_experiment is not None:
                            pools.stop()  # cancels the remote tasks
                    waiting = self._dispatch(waiting, pools, pending, progress)
                    if not pending:
                        continue
                    done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                    self._drain(sources, progress)
                    for future in done:
                        self._finish(pending.pop(future), future, progress)
                        pools.release(future)
                self._drain(sources, progress)
        finally:
            pools.shutdown()
        if self.stop.is_set():
            progress.note(self.stop_line())
        if self.stop.is_set() and not self.stopped:
            raise KeyboardInterrupt  # every stage has stopped and kept its checkpoint
        return self.outcomes

    def _dispatch(
        self,
        waiting: list[Stage],
        pools: WorkerPools,
        pending: dict[Future[StageOutcome], str],
        progress: PipelineProgress,
    ) -> list[Stage]:
        still_waiting = []
        for stage in waiting:
            blocker = next((n for n in stage.needs if self._did_not_complete(n)), None)
            folder = StageFolder(self.home.stages, self.identities[stage.name])
            if blocker is not None:
                self.outcomes[stage.name] = StageOutcome(
                    stage.name,
                    "skipped",
                    self.identities[stage.name],
                    error=f"needs '{blocker}', which did not complete",
                )
                progress.set_status(stage.name, "skipped", f"needs {blocker}")
            elif any(n not in self.outcomes for n in stage.needs):
                still_waiting.append(stage)
            elif folder.is_finished():
                folder.remove_leftover()
                outcome = record_reuse(self.job(stage), folder)
                self.outcomes[stage.name] = outcome
                progress.set_status(stage.name, "reused", f"cached {outcome.identity}")
            elif pools.idle:
                pending[pools.submit(execute_stage, self.job(stage))] = stage.name
            else:
                still_waiting.append(stage)
        return still_waiting

    def _skip_all(self, waiting: list[Stage], progress: PipelineProgress) -> list[Stage]:
        """The stages not started when the pipeline was stopped (``stop_line`` counts them)."""
        for stage in waiting:
            identity = self.identities[stage.name]
            self.outcomes[stage.name] = StageOutcome(
                stage.name, "skipped", identity, error="the pipeline was stopped"
            )
        return []

    def stop_line(self) -> str:
        """One line for a stopped pipeline: what stopped where, what never started."""
        stopped = [n for n, o in self.outcomes.items() if o.status in ("stopped", "killed")]
        kept = [n for n in stopped if self._has_checkpoint(n)]
        fresh = [n for n in stopped if n not in kept]
        unstarted = sum(o.error == "the pipeline was stopped" for o in self.outcomes.values())
        parts = [f"{', '.join(kept)} resumes from its last checkpoint"] if kept else []
        parts += [f"{', '.join(fresh)} starts over (no checkpoint yet)"] if fresh else []
        parts += [f"{unstarted} stage(s) not started"] if unstarted else []
        return f"stopped: {'; '.join(parts) or 'nothing was running'}; the same command continues"

    def _has_checkpoint(self, name: str) -> bool:
        folder = StageFolder(self.home.stages, self.identities[name])
        return (folder.checkpoints / CHECKPOINT_FILE).is_file()

    def _did_not_complete(self, name: str) -> bool:
        outcome = self.outcomes.get(name)
        return outcome is not None and outcome.status not in COMPLETED

    def _drain(self, sources: list[Any], progress: PipelineProgress) -> None:
        for events in sources:
            while True:
                try:
                    event = events.get_nowait()
                except queue.Empty:
                    break
                self._event(event, progress)

    def _event(self, event: dict[str, Any], progress: PipelineProgress) -> None:
        name = event.pop("stage")
        kind = event.pop("event")
        if kind == "started":
            if "run_id" in event:
                self.run_ids[name] = event["run_id"]
            notes = [f"on {event['node']}"] if "node" in event else []
            notes += ["resuming from checkpoint"] if event.get("resumed") else []
            progress.set_status(name, "running", ", ".join(notes))
        elif kind == "checkpoint":  # a cluster worker's: kept in the home
            self.pools.keep_checkpoint(name, event)
        elif kind == "lost":
            again = event["attempt"] + 1
            note = f"its node was lost; sent again from its last checkpoint (try {again})"
            progress.set_status(name, "running", note)
        else:
            progress.update(name, event)
            if self.watch is not None and not self.stopped and not self.watch(name, event):
                self.stopped = True
                self.stop.set()

    def _finish(self, name: str, future: Future[StageOutcome], progress: PipelineProgress) -> None:
        if self.cluster_experiment is not None:
            outcome = self.pools.outcome(name, future)
        elif worker_died(future):
            run_id = self.run_ids.get(name)
            if run_id is not None:  # the worker could not close the stage's run
                self.tracker.finish(run_id, status="FAILED", error=WORKER_DIED)
            outcome = StageOutcome(name, "failed", self.identities[name], run_id, error=WORKER_DIED)
        else:
            outcome = future.result()
        self.outcomes[name] = outcome
        if outcome.status == "finished":
            note = f"{outcome.seconds:.1f}s" + (" (resumed)" if outcome.resumed else "")
        else:
            note = outcome.error or ""
        if self.stop.is_set() and outcome.status in ("stopped", "killed"):
            return  # told in the one line the stopped pipeline ends with
        shown = {"killed": "failed", "stopped": "skipped"}.get(outcome.status, outcome.status)
        progress.set_status(name, shown, note)

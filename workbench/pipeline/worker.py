"""Runs one stage inside a worker process: lock, reuse or resume, track, publish."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from workbench.files import remove_unfinished_writes
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.identity import identity_values
from workbench.pipeline.stage import Stage, StageContext, StageStopped
from workbench.pipeline.stage_runs import recorded_run_id
from workbench.pipeline.worker_pools import ignore_interrupts, interruptible
from workbench.tracking import HASH_TAG, RUN_ID, STAGE_TAG, Tracker

if TYPE_CHECKING:
    from multiprocessing.queues import Queue
    from multiprocessing.synchronize import Event

_events: Queue[dict[str, Any]] | None = None
_stop: Event | None = None


def init_worker(
    events: Queue[dict[str, Any]] | None,
    torch_threads: int,
    pipeline_pid: int,
    stop: Event | None = None,
) -> None:
    """Pool initializer. One intra-op thread per worker: small networks run several times
    faster that way, and parallel stages do not oversubscribe the cores. The worker dies with
    the pipeline process; ``stop``, once set, stops its stage at the next logged step."""
    ignore_interrupts()  # until a stage's own code runs (``interruptible``)
    global _events, _stop
    _events, _stop = events, stop
    die_with(pipeline_pid)
    import torch

    torch.set_num_threads(torch_threads)


def die_with(pipeline_pid: int) -> None:
    """A worker whose pipeline was killed (SIGKILL leaves it no time to stop its pool) would
    go on training as an orphan, holding its stage's lock; on Linux the kernel kills it
    instead (PR_SET_PDEATHSIG), elsewhere it goes on to the end of its stage."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != pipeline_pid:  # the pipeline died before the call above
        os._exit(1)


@dataclass(frozen=True)
class StageJob:
    stage: Stage
    identity: str
    inputs: dict[str, Path]
    stages_root: Path
    tracking_uri: str
    artifact_root: Path | None
    experiment_id: str
    parent_run_id: str | None
    on_checkpoint: Callable[[Path, str], None] | None = None
    """Called with each checkpoint the stage saves and its MLflow run (a cluster worker sends
    both to the pipeline's driver, so that a lost node costs at most one checkpoint's work)."""


@dataclass
class StageOutcome:
    name: str
    status: str  # finished | reused | failed | killed | stopped
    identity: str
    run_id: str | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    seconds: float = 0.0
    resumed: bool = False
    cluster_s: dict[str, float] = field(default_factory=dict)
    """A cluster stage's: seconds the cluster added around it, by step (``ray_executor``)."""


def _emit(name: str, event: str, **fields: Any) -> None:
    if _events is not None:
        _events.put({"stage": name, "event": event, **fields})


def execute_stage(job: StageJob) -> StageOutcome:
    if _stop is not None and _stop.is_set():  # stopped while this stage waited for a worker
        return StageOutcome(job.stage.name, "stopped", job.identity, error="stopped")
    folder = StageFolder(job.stages_root, job.identity)
    tracker = Tracker(job.tracking_uri, job.artifact_root)

    def waiting(holder: str, seconds: float) -> None:
        print(
            f"workbench: {job.stage.name} waits for its stage lock, held by {holder} "
            f"({seconds:.0f} s so far)",
            file=sys.stderr,
            flush=True,
        )

    with folder.lock(waiting):
        if folder.is_finished():  # another pipeline on the same home finished it meanwhile
            return record_reuse(job, folder)
        damaged = folder.set_aside_damaged()
        if damaged is not None:
            aside, reason = damaged
            print(
                f"workbench: {job.stage.name}: its cached result is damaged ({reason}); "
                f"kept as {aside.name}, and the stage runs again",
                file=sys.stderr,
                flush=True,
            )
        return _run_locked(tracker, job, folder)


def record_reuse(job: StageJob, folder: StageFolder) -> StageOutcome:
    """A reused stage adds no MLflow run: its outcome names the run that produced the cached
    result (the pipeline's parent run lists what it reused, ``reused.json``)."""
    metrics = folder.manifest().get("metrics", {})
    return StageOutcome(job.stage.name, "reused", job.identity, recorded_run_id(folder), metrics)


def _recorded_run(tracker: Tracker, job: StageJob, folder: StageFolder) -> str | None:
    """The MLflow run an interrupted attempt of this stage recorded (``.partial/run_id``),
    if it is this stage's: anything else there (garbage, a truncated id, another stage's
    run, the id of a store since replaced) gets the stage a new run."""
    try:
        text = folder.run_id_file.read_bytes()[:64].decode("ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    if not RUN_ID.fullmatch(text) or tracker.run_tag(text, HASH_TAG) != job.identity:
        return None
    return text


def _open_run(tracker: Tracker, job: StageJob, folder: StageFolder) -> tuple[str, bool]:
    """The stage's MLflow run: the interrupted one when resuming, else a new one."""
    recorded = _recorded_run(tracker, job, folder)
    if recorded is not None:
        tracker.resume_run(recorded, job.parent_run_id)
        return recorded, True
    run_id = tracker.start_run(
        job.experiment_id,
        job.stage.label,
        tags={STAGE_TAG: job.stage.name, HASH_TAG: job.identity, **job.stage.tags},
        parent_run_id=job.parent_run_id,
    )
    if folder.run_id_file.is_dir():  # a damaged .partial: the folder in the id's place goes
        shutil.rmtree(folder.run_id_file)
    folder.run_id_file.write_text(run_id)
    tracker.log_params(run_id, job.stage.config_dict())
    tracker.log_dict(run_id, job.stage.config_dict(), "config.yaml")
    return run_id, False


def _run_locked(tracker: Tracker, job: StageJob, folder: StageFolder) -> StageOutcome:
    name = job.stage.name
    folder.prepare()
    run_id, resumed = _open_run(tracker, job, folder)
    context = StageContext(
        name=name,
        config=job.stage.config,
        inputs=job.inputs,
        output=folder.output,
        checkpoint_dir=folder.checkpoints,
        run_id=run_id,
        tracker=tracker,
        events=_events,
        stop=_stop,
        on_checkpoint=job.on_checkpoint,
    )
    has_checkpoint = any(folder.checkpoints.iterdir())
    _emit(name, "started", resumed=resumed and has_checkpoint, run_id=run_id)
    start = time.monotonic()
    try:
        with interruptible():
            metrics = dict(job.stage.run(context) or {})
    except StageStopped:
        tracker.finish(run_id, status="KILLED", error="stopped by its pipeline")
        return StageOutcome(name, "stopped", job.identity, run_id, error="stopped")
    except KeyboardInterrupt:
        tracker.finish(run_id, status="KILLED", error="interrupted")
        return StageOutcome(name, "killed", job.identity, run_id, error="interrupted")
    except Exception as error:
        message = f"{type(error).__name__}: {error}"
        (folder.partial / "error.log").write_text(traceback.format_exc())
        tracker.finish(run_id, status="FAILED", error=message)
        return StageOutcome(name, "failed", job.identity, run_id, error=message)
    seconds = time.monotonic() - start
    remove_unfinished_writes(folder.output)  # of an earlier, killed run of this stage
    if metrics:  # once: a kill before the publish below makes a resumed stage return them again
        context.log_new_metrics(metrics, step=0)
    tracker.log_artifacts(run_id, folder.output, "output")
    folder.publish(
        {
            "stage": name,
            "identity": job.identity,
            "kind": job.stage.kind,
            "schema": job.stage.schema,
            # what the identity hashes (the values set away from their defaults): a key that
            # leaves the code at its default leaves every manifest readable; the run's whole
            # config is its MLflow params and config.yaml
            "config": identity_values(job.stage.config),
            "inputs": {need: str(path) for need, path in job.inputs.items()},
            "run_id": run_id,
            "metrics": metrics,
            "seconds": seconds,
            "host": socket.gethostname(),
            "pid": os.getpid(),
        }
    )
    tracker.finish(run_id)
    return StageOutcome(
        name,
        "finished",
        job.identity,
        run_id,
        metrics,
        seconds=seconds,
        resumed=resumed and has_checkpoint,
    )

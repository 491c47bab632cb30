"""A pipeline's stages as Ray tasks on a cluster (``run-pipeline PROFILE --ray ADDRESS``).

The driver keeps the home: the stage cache, the MLflow runs, the stage locks. For each stage
that is not cached it holds the stage's lock, packs the stages it needs as bundles (put into
Ray's object store once each) and sends the stage to the cluster as a task asking for one CPU
(and a GPU where its config asks for CUDA). The worker needs no shared file system: it checks
that its environment is the driver's, unpacks the inputs into a scratch home, runs the stage
there as ``--jobs`` would (``execute_stage``), and sends back the stage's bundle with its
MLflow run inside, which the driver imports under the stage's identity and tags, nested under
the pipeline's run, as ``runs import`` does.

Each checkpoint the stage saves travels to the driver at once, with the metrics logged so
far, and is kept in the stage's ``.partial`` folder of the home. A task lost with its node is
sent again, from that checkpoint; so is a stage interrupted by Ctrl-C (which cancels the
remote tasks) when the same command runs again. At most one checkpoint interval is lost.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import json
import logging
import math
import os
import platform
import shutil
import socket
import tempfile
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import ray
from ray.exceptions import AuthenticationError, RayTaskError, TaskCancelledError
from ray.util.queue import Queue
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from workbench.errors import WorkbenchInputError, first_line
from workbench.files import atomic_path
from workbench.home import DATABASE_FILE, Home
from workbench.machine import package_version
from workbench.pipeline import worker
from workbench.pipeline.artifacts import StageFolder, write_json
from workbench.pipeline.bundle import ImportedStage, import_bundle, write_bundle
from workbench.pipeline.run_bundle import import_run_bundle, write_run_bundle
from workbench.pipeline.skill_stages import SKILL_STAGE_CONFIGS
from workbench.pipeline.stage import CHECKPOINT_FILE, Stage
from workbench.pipeline.stages import TASK_RUN_KIND
from workbench.pipeline.worker import StageJob, StageOutcome, execute_stage
from workbench.pipeline.worker_pools import WORKER_DIED, WorkerPools, worker_died
from workbench.run_config import TaskRunConfig
from workbench.tracking import HASH_TAG, ROOT_RECORD, STAGE_TAG, Tracker

PORTABLE_KINDS: dict[str, Any] = {TASK_RUN_KIND: TaskRunConfig, **SKILL_STAGE_CONFIGS}
"""Stage kinds that run on the cluster; the others (the timing table, the report) read the
home and run beside the driver."""
REMOTE_METRICS = "remote-metrics.json"
"""Beside a remote stage's checkpoint in the home: the metrics it had logged by then."""
MAX_ATTEMPTS = 3
"""Tries of a stage whose node is lost (each from the last checkpoint the driver holds)."""
REMOTE_EXPERIMENT = "remote-stage"


def environment() -> dict[str, str]:
    """What a worker must share with its driver for a stage to mean the same on both."""
    return {
        "workbench": package_version("workbench"),
        "torch": package_version("torch"),
        "mujoco": package_version("mujoco"),
        "python": platform.python_version(),
    }


def environment_mismatch(driver: dict[str, str], here: dict[str, str]) -> str | None:
    """One line naming both environments where they differ, or None."""
    differs = [key for key in driver if driver[key] != here.get(key)]
    if not differs:
        return None
    mine = ", ".join(f"{key} {here.get(key)}" for key in differs)
    theirs = ", ".join(f"{key} {driver[key]}" for key in differs)
    return (
        f"worker {socket.gethostname()} has {mine}; the driver has {theirs}: install the same "
        "on every node"
    )


@dataclass(frozen=True)
class RemoteJob:
    """What a cluster worker is sent: the stage, its inputs as bundles, its last checkpoint."""

    stage: Stage
    identity: str
    inputs: dict[str, str]  # need -> identity
    input_bundles: dict[str, Any]  # identity -> ObjectRef of the bundle's bytes
    checkpoint: bytes | None
    metrics: dict[str, list[tuple[int, float]]]
    events: Queue
    driver: dict[str, str]


@dataclass
class RemoteResult:
    status: str  # finished | failed | refused
    node: str
    bundle: bytes | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    resumed: bool = False
    error: str | None = None
    phases: dict[str, float] = field(default_factory=dict)
    """Seconds of the steps around the stage (``Phases``): the worker's, then the driver's."""
    wall: float = 0.0
    """Seconds from the task's start on the worker to its return."""


class Phases:
    """Seconds spent in each named step, for what the cluster adds to a stage: the worker's
    checks, scratch store, inputs and result; the driver's packing, dispatch and import."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def timed(self, name: str) -> Iterator[None]:
        started = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - started


class _Relay:
    """The worker's progress events, sent to the driver's queue, naming the node."""

    def __init__(self, events: Queue, node: str) -> None:
        self.events, self.node = events, node

    def put(self, event: dict[str, Any]) -> None:
        event = {k: v for k, v in event.items() if k != "run_id"}  # the scratch home's
        self.events.put({**event, "node": self.node})


def run_remote_stage(job: RemoteJob) -> RemoteResult:
    """On a cluster worker: the stage in a scratch home, from its inputs and checkpoint."""
    started = time.perf_counter()
    node = socket.gethostname()
    phases = Phases()
    with phases.timed("check"):
        mismatch = environment_mismatch(job.driver, environment())
    if mismatch is not None:
        return RemoteResult("refused", node, error=mismatch)
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="workbench-stage-") as scratch:
        with phases.timed("scratch store"):
            home = scratch_home(Path(scratch))
            tracker = Tracker(home.tracking_uri, home.artifact_root)
            experiment_id = tracker.experiment(REMOTE_EXPERIMENT)
        with phases.timed("inputs"):
            for identity, ref in job.input_bundles.items():
                path = Path(scratch) / f"input-{identity}.tar.gz"
                path.write_bytes(ray.get(ref))
                import_bundle(path, home.stages, PORTABLE_KINDS)
        folder = StageFolder(home.stages, job.identity)
        if job.checkpoint is not None:
            _seed_checkpoint(tracker, experiment_id, job, folder)
        relay = _Relay(job.events, node)

        def send_checkpoint(path: Path, run_id: str) -> None:
            logged = tracker.client.get_run(run_id).data.metrics
            metrics = {key: tracker.metric_history(run_id, key) for key in logged}
            data = path.read_bytes()
            relay.put(
                {"stage": job.stage.name, "event": "checkpoint", "data": data, "metrics": metrics}
            )

        worker._events = relay  # type: ignore[assignment]  # the worker module's event sink
        stage_job = StageJob(
            stage=job.stage,
            identity=job.identity,
            inputs={need: home.stages / identity for need, identity in job.inputs.items()},
            stages_root=home.stages,
            tracking_uri=home.tracking_uri,
            artifact_root=home.artifact_root,
            experiment_id=experiment_id,
            parent_run_id=None,
            on_checkpoint=send_checkpoint,
        )
        outcome = execute_stage(stage_job)
        if outcome.status != "finished":
            return RemoteResult("failed", node, error=outcome.error or outcome.status)
        with phases.timed("result"):
            path = Path(scratch) / "result.tar.gz"
            write_run_bundle(home, {job.stage.name: job.identity}, path, REMOTE_EXPERIMENT)
            bundle = path.read_bytes()
        return RemoteResult(
            "finished",
            node,
            bundle,
            outcome.metrics,
            outcome.seconds,
            outcome.resumed,
            phases=phases.seconds,
            wall=time.perf_counter() - started,
        )


@functools.cache
def _pristine_store() -> Path:
    """A home whose MLflow store has its schema and the remote experiment, made once per
    worker process: making a schema takes about a second, a copy of it milliseconds."""
    home = Home(Path(tempfile.mkdtemp(prefix="workbench-store-"))).create()
    atexit.register(shutil.rmtree, home.root, True)
    Tracker(home.tracking_uri, home.artifact_root).experiment(REMOTE_EXPERIMENT)
    return home.root


def scratch_home(root: Path) -> Home:
    """A new home at ``root`` with a copy of the pristine MLflow store (the copy follows its
    new folder on first open: ``follow_moved_home``)."""
    home = Home(root).create()
    for name in (DATABASE_FILE, ROOT_RECORD):
        shutil.copyfile(_pristine_store() / name, root / name)
    return home


def _seed_checkpoint(tracker: Tracker, experiment_id: str, job: RemoteJob, folder: StageFolder):
    """The scratch home as the stage's interrupted attempt left it: its checkpoint, and its
    run holding the metrics logged up to it, so that the stage resumes and logs each
    (key, step) once."""
    folder.prepare()
    assert job.checkpoint is not None
    (folder.checkpoints / CHECKPOINT_FILE).write_bytes(job.checkpoint)
    tags = {STAGE_TAG: job.stage.name, HASH_TAG: job.identity, **job.stage.tags}
    run_id = tracker.start_run(experiment_id, job.stage.label, tags)
    by_step: dict[int, dict[str, float]] = {}
    for key, history in job.metrics.items():
        for step, value in history:
            by_step.setdefault(int(step), {})[key] = value
    for step in sorted(by_step):
        tracker.log_metrics(run_id, by_step[step], step)
    tracker.finish(run_id, status="KILLED")
    folder.run_id_file.write_text(run_id)


def wants_gpu(stage: Stage) -> bool:
    search = getattr(getattr(stage.config, "lookahead", None), "search", None)
    return str(getattr(search, "device", "cpu")).startswith("cuda")


def connect(address: str) -> None:
    """Join the Ray cluster at ``address`` (``auto``: ``RAY_ADDRESS`` or the one running
    here), or a one-line error."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    host = address.rpartition(":")[0] if ":" in address else address
    options: dict[str, Any] = {"_node_ip_address": "127.0.0.1"} if host == "127.0.0.1" else {}
    try:
        ray.init(
            address=address,
            logging_level=logging.ERROR,
            log_to_driver=False,
            ignore_reinit_error=True,
            **options,
        )
    except AuthenticationError:
        raise WorkbenchInputError(
            f"--ray {address}: the cluster there refused this driver's token (or it has none): "
            "copy the head's ~/.ray/auth_token here or point RAY_AUTH_TOKEN_PATH at it "
            "(docs/cluster.md)"
        ) from None
    except Exception as error:  # Ray's: no cluster there, a refused connection
        raise WorkbenchInputError(
            f"--ray {address}: no Ray cluster can be joined there ({type(error).__name__}: "
            f"{first_line(error, 200)}); start one with 'ray start --head' (docs/cluster.md)"
        ) from None


class RayPools:
    """The scheduler's worker pools on a Ray cluster: as many stages at once as the cluster
    has CPUs, each driven by a thread of the driver that holds the stage's lock, sends its
    task (again, if its node is lost) and waits for its result; ``outcome`` imports it."""

    def __init__(self, home: Home, experiment: str, parent_run_id: str, local: WorkerPools) -> None:
        self.home, self.experiment, self.parent_run_id = home, experiment, parent_run_id
        self.local = local  # the stages of kinds that read the home run in its process
        # on the driver's own node: a worker node lost must not take the queue with it
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
        self.events = Queue(actor_options={"num_cpus": 0, "scheduling_strategy": here})
        self.driver = environment()
        self._threads = ThreadPoolExecutor(max_workers=256)
        self._bundles: dict[str, Any] = {}  # identity -> ObjectRef
        self._running: dict[str, Any] = {}  # stage name -> its task's ObjectRef
        self._locks: dict[Future[Any], contextlib.ExitStack] = {}
        self._jobs: dict[Future[Any], StageJob] = {}
        self._stopped = threading.Event()
        self._slots, self._slots_read = 1, -math.inf

    @property
    def idle(self) -> int:
        """Slots free: the cluster's CPUs (asked of Ray at most once a second: the scheduler
        asks for every waiting stage, four times a second) less the stages in flight."""
        if time.monotonic() - self._slots_read > 1.0:
            self._slots = int(ray.cluster_resources().get("CPU", 1))
            self._slots_read = time.monotonic()
        return max(0, self._slots - len(self._jobs))

    def submit(self, task: Any, job: StageJob) -> Future[Any]:
        """``job`` on the cluster where its kind is portable, else ``task(job)`` here."""
        if job.stage.kind not in PORTABLE_KINDS:
            future = self.local.submit(task, job)
        else:
            lock = contextlib.ExitStack()
            future = self._threads.submit(self._drive, job, lock)
            self._locks[future] = lock
        self._jobs[future] = job
        return future

    def release(self, future: Future[Any]) -> None:
        job = self._jobs.pop(future, None)
        if job is not None and job.stage.kind not in PORTABLE_KINDS:
            self.local.release(future)
        lock = self._locks.pop(future, None)
        if lock is not None:
            lock.close()

    def stop(self) -> None:
        """Cancel the running tasks (Ctrl-C): their checkpoints are already in the home."""
        self._stopped.set()
        for ref in list(self._running.values()):
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)

    def shutdown(self) -> None:
        self.stop()
        self._threads.shutdown(wait=True)
        self.local.shutdown()
        for lock in self._locks.values():
            lock.close()

    def keep_checkpoint(self, name: str, event: dict[str, Any]) -> None:
        """A remote stage's checkpoint, kept in its ``.partial`` folder of the home."""
        job = next((j for j in self._jobs.values() if j.stage.name == name), None)
        if job is None:
            return
        folder = StageFolder(self.home.stages, job.identity)
        folder.checkpoints.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder.checkpoints / CHECKPOINT_FILE) as temporary:
            temporary.write_bytes(event["data"])
        write_json(folder.partial / REMOTE_METRICS, event["metrics"])

    def _input_bundle(self, name: str, identity: str) -> Any:
        if identity not in self._bundles:
            with tempfile.TemporaryDirectory(dir=self.home.stages, prefix=".send-") as scratch:
                path = Path(scratch) / "input.tar.gz"
                write_bundle(self.home.stages, {name: identity}, path, {})
                self._bundles[identity] = ray.put(path.read_bytes())
        return self._bundles[identity]

    def _drive(self, job: StageJob, lock: contextlib.ExitStack) -> tuple[str, Any]:
        folder = StageFolder(self.home.stages, job.identity)
        lock.enter_context(folder.lock())
        if folder.is_finished():  # another driver of this home finished it meanwhile
            return "reused", None
        stage = job.stage
        phases = Phases()
        inputs = {need: path.name for need, path in job.inputs.items()}
        with phases.timed("pack inputs"):
            bundles = {
                identity: self._input_bundle(need, identity) for need, identity in inputs.items()
            }
        remote = ray.remote(run_remote_stage).options(
            num_cpus=1, num_gpus=1 if wants_gpu(stage) else 0, max_retries=0
        )
        for attempt in range(1, MAX_ATTEMPTS + 1):
            if self._stopped.is_set():
                return "stopped", None
            checkpoint_file = folder.checkpoints / CHECKPOINT_FILE
            metrics_file = folder.partial / REMOTE_METRICS
            checkpoint = checkpoint_file.read_bytes() if checkpoint_file.is_file() else None
            metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else {}
            spec = RemoteJob(
                stage, job.identity, inputs, bundles, checkpoint, metrics, self.events, self.driver
            )
            sent = time.perf_counter()
            ref = remote.remote(spec)
            self._running[stage.name] = ref
            try:
                result: RemoteResult = ray.get(ref)
                dispatch = time.perf_counter() - sent - result.wall  # scheduling, start, transfer
                result.phases.update({**phases.seconds, "dispatch": dispatch})
                return "result", result
            except TaskCancelledError:
                return "stopped", None
            except RayTaskError as error:  # the stage's own code raised
                return "failed", f"{type(error.cause).__name__}: {first_line(error.cause)}"
            except Exception as error:  # the node, the worker or the object store was lost
                if attempt == MAX_ATTEMPTS or self._stopped.is_set():
                    return "failed", f"its node was lost {attempt} times ({type(error).__name__})"
                self.events.put({"stage": stage.name, "event": "lost", "attempt": attempt})
                time.sleep(1.0)  # the last checkpoint's event reaches the home first
            finally:
                self._running.pop(stage.name, None)
        return "failed", "unreachable"

    def outcome(self, name: str, future: Future[Any]) -> StageOutcome:
        """The stage's outcome; a remote result is imported into the home first."""
        job = self._jobs[future]
        if job.stage.kind not in PORTABLE_KINDS:
            if worker_died(future):
                return StageOutcome(name, "failed", job.identity, error=WORKER_DIED)
            return future.result()
        kind, value = future.result()
        if kind == "reused":
            return worker.record_reuse(job, StageFolder(self.home.stages, job.identity))
        if kind in ("stopped", "failed"):
            return StageOutcome(
                name, kind, job.identity, error=value if kind == "failed" else "stopped"
            )
        result: RemoteResult = value
        if result.status != "finished":
            return StageOutcome(name, "failed", job.identity, error=result.error)
        phases = Phases()
        with phases.timed("import"):
            imported = self._import(job, result)
        folder = StageFolder(self.home.stages, job.identity)
        folder.remove_leftover()
        return StageOutcome(
            name,
            "finished",
            job.identity,
            imported.run_id,
            result.metrics,
            seconds=result.seconds,
            resumed=result.resumed,
            cluster_s={**result.phases, **phases.seconds},
        )

    def _import(self, job: StageJob, result: RemoteResult) -> ImportedStage:
        assert result.bundle is not None
        with tempfile.TemporaryDirectory(dir=self.home.stages, prefix=".receive-") as scratch:
            path = Path(scratch) / f"{job.identity}.tar.gz"
            path.write_bytes(result.bundle)
            (imported,) = import_run_bundle(
                self.home,
                path,
                {job.stage.kind: type(job.stage.config)},
                self.experiment,
                lambda _: dict(job.stage.tags),
                parent_run_id=self.parent_run_id,
                locked=True,
            )
        if imported.identity != job.identity:
            raise WorkbenchInputError(
                f"stage '{job.stage.name}' came back from the cluster as {imported.identity}, "
                f"not {job.identity}: the worker's code is not the driver's"
            )
        return imported

"""The stage engine: reuse, resume after SIGKILL, failure isolation, parallel stages."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st
from mlflow import MlflowClient

from tests.conftest import read_trace
from tests.engine_stages import (
    DatasetConfig,
    FitConfig,
    RendezvousConfig,
    fit_regressor,
    make_dataset,
    rendezvous,
    two_stage_pipeline,
)
from workbench.home import Home
from workbench.pipeline import Stage, run_pipeline, runner
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.stage import CHECKPOINT_FILE
from workbench.pipeline.worker import StageOutcome
from workbench.tracking import ERROR_TAG, STAGE_TAG, Tracker

REPO = Path(__file__).resolve().parent.parent
FIT = "test.fit"


def stage_runs(home, experiment: str, parent_run_id: str) -> dict[str, object]:
    client = MlflowClient(home.tracking_uri)
    exp = client.get_experiment_by_name(experiment)
    runs = client.search_runs(
        [exp.experiment_id], filter_string=f"tags.mlflow.parentRunId = '{parent_run_id}'"
    )
    return {run.data.tags[STAGE_TAG]: run for run in runs}


@pytest.mark.slow
def test_a_stage_only_finished_stages_read_is_not_run(home, tmp_path):
    """The data stage's folder is gone (a library imported without its records): the fit it
    fed is cached, so data is not needed and does not run; a fit that is not cached needs it."""
    trace = tmp_path / "trace"
    first = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={})
    shutil.rmtree(home.stages / first.outcomes["data"].identity)
    again = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={})
    assert again.ok
    assert [o.status for o in again.outcomes.values()] == ["not needed", "reused"]
    assert read_trace(trace).count("make_dataset") == 1

    other_fit = run_pipeline(
        two_stage_pipeline(str(trace), epochs=2), home=home, experiment="e", config={}
    )
    assert [o.status for o in other_fit.outcomes.values()] == ["finished", "finished"]
    assert read_trace(trace).count("make_dataset") == 2


@pytest.mark.slow
def test_second_invocation_reuses_both_stages(home, tmp_path):
    trace = tmp_path / "trace"
    first = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={})
    assert first.ok
    assert [o.status for o in first.outcomes.values()] == ["finished", "finished"]
    ran = read_trace(trace)
    assert ran.count("make_dataset") == 1 and ran.count("fit epoch 5") == 1

    second = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={})
    assert [o.status for o in second.outcomes.values()] == ["reused", "reused"]
    assert read_trace(trace) == ran, "a reused stage must not run again"
    assert second.outcomes["fit"].metrics == first.outcomes["fit"].metrics

    assert stage_runs(home, "e", second.run_id) == {}, "a reused stage adds no MLflow run"
    client = MlflowClient(home.tracking_uri)
    reused = Tracker(home.tracking_uri).read_dict(second.run_id, "reused.json")
    assert {name: entry["run_id"] for name, entry in reused.items()} == {
        name: outcome.run_id for name, outcome in first.outcomes.items()
    }
    assert client.get_run(second.run_id).data.tags["workbench.reused"] == "2"
    assert second.outcomes["fit"].run_id == first.outcomes["fit"].run_id
    weights = json.loads(
        (home.stages / first.outcomes["fit"].identity / "weights.json").read_text()
    )
    assert abs(weights[1] - (-2.0)) < 0.1, "the regressor stage really fits its data"

    third = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={})
    assert third.run_id == second.run_id, "a cached no-op records its reuse on the last no-op"
    other = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={"k": 1})
    assert other.run_id not in (first.run_id, second.run_id), "another config: its own run"
    experiment = client.get_experiment_by_name("e").experiment_id
    assert len(client.search_runs([experiment])) == 5, "3 pipeline runs and the 2 stages' runs"


def test_an_interrupt_before_any_stage_leaves_no_empty_pipeline_run(home, tmp_path, monkeypatch):
    def interrupted(self, progress):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner._Scheduler, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(two_stage_pipeline(str(tmp_path / "t")), home=home, experiment="e", config={})
    client = MlflowClient(home.tracking_uri)
    experiment = client.get_experiment_by_name("e").experiment_id
    assert client.search_runs([experiment]) == []


def test_the_stop_line_says_which_stopped_stage_resumes_and_which_starts_over(home, tmp_path):
    """A stage stopped before its first checkpoint starts over; one line says so."""
    stages = two_stage_pipeline(str(tmp_path / "t"))
    ordered = runner.stage_order(stages)
    identities = runner.stage_identities(ordered)
    scheduler = runner._Scheduler(ordered, identities, set(), home, None, "0", "parent", 1)
    for name in identities:
        scheduler.outcomes[name] = StageOutcome(name, "stopped", identities[name])
    checkpoints = StageFolder(home.stages, identities["data"]).checkpoints
    checkpoints.mkdir(parents=True)
    (checkpoints / CHECKPOINT_FILE).write_bytes(b"state")
    assert scheduler.stop_line() == (
        "stopped: data resumes from its last checkpoint; fit starts over (no checkpoint yet); "
        "the same command continues"
    )


@pytest.mark.slow
def test_a_kill_between_publishing_and_clean_up_leaves_nothing_behind(home, tmp_path):
    """A kill after ``publish`` renamed the output and before it removed the rest of the
    ``.partial`` folder (checkpoints, run id): the next run reuses the stage and removes it."""
    trace = tmp_path / "trace"
    first = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={})
    leftover = home.stages / f"{first.outcomes['fit'].identity}.partial"
    (leftover / "checkpoint").mkdir(parents=True)
    (leftover / "checkpoint" / "state.pt").write_bytes(b"old")
    (leftover / "run_id").write_text(first.outcomes["fit"].run_id)
    second = run_pipeline(two_stage_pipeline(str(trace)), home=home, experiment="e", config={})
    assert [o.status for o in second.outcomes.values()] == ["reused", "reused"]
    assert not list(home.stages.glob("*.partial"))


@pytest.mark.slow
def test_a_write_killed_before_its_rename_leaves_nothing_in_the_finished_stage(home, tmp_path):
    """A SIGKILL inside an atomic write leaves its temporary file in the stage's output; the
    resumed stage finishes without it, in its folder and in its MLflow artifacts."""
    from workbench.files import TEMPORARY_PREFIX
    from workbench.pipeline import stage_identities

    stages = two_stage_pipeline(str(tmp_path / "trace"))
    identity = stage_identities(stages)["fit"]
    output = home.stages / f"{identity}.partial" / "output"
    output.mkdir(parents=True)
    half_written = output / f"{TEMPORARY_PREFIX}0badf00d-weights.json"
    half_written.write_text("[1.0, ")
    result = run_pipeline(stages, home=home, experiment="e", config={})
    assert result.ok
    finished = home.stages / identity
    assert (finished / "weights.json").is_file()
    assert not list(finished.rglob(f"{TEMPORARY_PREFIX}*"))
    artifacts = MlflowClient(home.tracking_uri).list_artifacts(
        result.outcomes["fit"].run_id, "output"
    )
    assert "output/weights.json" in {a.path for a in artifacts}
    assert not [a.path for a in artifacts if TEMPORARY_PREFIX in a.path]


@pytest.mark.slow
def test_changed_config_recomputes_only_downstream(home, tmp_path):
    trace = tmp_path / "trace"
    run_pipeline(two_stage_pipeline(str(trace), epochs=2), home=home, experiment="e", config={})
    changed = run_pipeline(
        two_stage_pipeline(str(trace), epochs=3), home=home, experiment="e", config={}
    )
    assert changed.outcomes["data"].status == "reused"
    assert changed.outcomes["fit"].status == "finished"
    assert read_trace(trace).count("make_dataset") == 1


def start_two_stage_pipeline(
    home, trace, epochs: int, pause: float, siblings: int = 0, jobs: int = 1
) -> subprocess.Popen:
    """The two-stage pipeline in a process (and session) of its own."""
    command = [sys.executable, "-m", "tests.run_two_stage", str(home.root), str(trace)]
    return subprocess.Popen(
        [*command, str(epochs), str(pause), str(siblings), str(jobs)],
        cwd=REPO,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


@pytest.mark.slow
def test_sigkill_mid_stage_resumes_from_checkpoint(home, tmp_path):
    trace = tmp_path / "trace"
    process = start_two_stage_pipeline(home, trace, epochs=8, pause=0.4)
    deadline = time.monotonic() + 120
    while "fit epoch 2" not in read_trace(trace):
        assert process.poll() is None, "pipeline ended before it could be killed"
        assert time.monotonic() < deadline, "stage never reached epoch 2"
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)  # the pipeline and its worker processes
    process.wait()
    before = read_trace(trace)
    last_before = max(int(line.split()[-1]) for line in before if line.startswith("fit epoch"))
    assert last_before < 7, "the kill must land in the middle of the stage"
    partials = list(home.stages.glob("*.partial"))
    assert len(partials) == 1 and not (partials[0] / "output" / "weights.json").exists()

    result = run_pipeline(
        two_stage_pipeline(str(trace), 8, 0.4),
        home=home,
        experiment="engine-test",
        config={"epochs": 8},
    )
    assert result.ok
    assert result.outcomes["data"].status == "reused"
    assert result.outcomes["fit"].status == "finished" and result.outcomes["fit"].resumed
    after = read_trace(trace)[len(before) :]
    resumed_epochs = [int(line.split()[-1]) for line in after]
    assert resumed_epochs[0] in (last_before + 1, last_before + 2), "resumed, not restarted"
    assert resumed_epochs[-1] == 7
    assert read_trace(trace).count("make_dataset") == 1
    assert not list(home.stages.glob("*.partial"))

    client = MlflowClient(home.tracking_uri)
    exp = client.get_experiment_by_name("engine-test")
    statuses = sorted(r.info.status for r in client.search_runs([exp.experiment_id]))
    assert "RUNNING" not in statuses
    assert "KILLED" in statuses, "the killed pipeline's parent run is closed as KILLED"
    fit_run = client.get_run(result.outcomes["fit"].run_id)
    assert fit_run.info.status == "FINISHED"
    losses = client.get_metric_history(fit_run.info.run_id, "loss")
    assert sorted({m.step for m in losses}) == list(range(8)), "one run holds the whole curve"


def wait_for_trace(process: subprocess.Popen, trace: Path, line: str) -> None:
    """Until the running pipeline's stages have traced ``line``."""
    deadline = time.monotonic() + 120
    while line not in read_trace(trace):
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)


@pytest.mark.slow
def test_workers_die_with_a_killed_pipeline(home, tmp_path):
    """SIGKILL of the pipeline process alone: its stage worker stops too (no orphan that goes
    on training and holds the stage's lock)."""
    trace = tmp_path / "trace"
    process = start_two_stage_pipeline(home, trace, epochs=40, pause=0.2)
    try:
        wait_for_trace(process, trace, "fit epoch 1")
        os.kill(process.pid, signal.SIGKILL)  # the pipeline only, not its process group
        process.wait()
        time.sleep(1.0)
        lines = len(read_trace(trace))
        time.sleep(1.5)  # a surviving worker would log ~7 more epochs
        assert len(read_trace(trace)) == lines, "the stage worker outlived its pipeline"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)


@pytest.mark.slow
def test_a_killed_stage_worker_fails_its_own_stage_alone(home, tmp_path):
    """SIGKILL of one stage's worker process (the out-of-memory killer's way): that stage
    fails with a message saying so and its MLflow run is closed, the stage running beside it
    goes on to its end, and a rerun resumes the killed stage from its checkpoint."""
    trace = tmp_path / "trace"
    epochs = 30  # 9 s a stage: the sibling starts inside that, a fresh worker's imports and all
    process = start_two_stage_pipeline(home, trace, epochs=epochs, pause=0.3, siblings=1, jobs=2)
    try:
        sibling = Path(f"{trace}.sib0")
        wait_for_trace(process, sibling, "fit epoch 0")  # the two run side by side
        wait_for_trace(process, trace, "fit epoch 1")
        os.kill(int(Path(f"{trace}.pid").read_text()), signal.SIGKILL)
        assert process.wait(timeout=120) == 1
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    assert read_trace(sibling)[-1] == f"fit epoch {epochs - 1}", "the sibling ran to its end"
    killed_at = int(read_trace(trace)[-1].split()[-1])
    assert killed_at < epochs - 1, "the kill landed inside the stage"
    client = MlflowClient(home.tracking_uri)
    experiment = client.get_experiment_by_name("engine-test").experiment_id
    runs = {r.data.tags.get(STAGE_TAG, "pipeline"): r for r in client.search_runs([experiment])}
    assert {name: run.info.status for name, run in runs.items()} == {
        "data": "FINISHED",
        "fit": "FAILED",
        "sibling0": "FINISHED",
        "pipeline": "FAILED",
    }
    assert "its worker process died" in runs["fit"].data.tags[ERROR_TAG]

    before = len(read_trace(trace))
    stages = [
        *two_stage_pipeline(str(trace), epochs, 0.3),
        Stage(
            "sibling0",
            fit_regressor,
            FitConfig(trace=str(sibling), epochs=epochs, pause=0.3),
            ("data",),
            kind="test.fit",
        ),
    ]
    result = run_pipeline(stages, home=home, experiment="engine-test", config={"epochs": epochs})
    assert {name: o.status for name, o in result.outcomes.items()} == {
        "data": "reused",
        "fit": "finished",
        "sibling0": "reused",
    }
    assert result.outcomes["fit"].resumed
    resumed_at = int(read_trace(trace)[before].split()[-1])
    assert resumed_at in (killed_at + 1, killed_at + 2), "resumed, not restarted"


@pytest.mark.slow
def test_an_interrupt_of_the_pipeline_alone_stops_its_stages_at_their_next_step(home, tmp_path):
    """SIGINT to the pipeline process only (not its group, as Ctrl-C would): the running stage
    stops at its next logged epoch, keeps its checkpoint, the stages queued behind it never
    start, and every run is closed as KILLED."""
    trace = tmp_path / "trace"
    process = start_two_stage_pipeline(home, trace, epochs=40, pause=0.2, siblings=2)
    try:
        wait_for_trace(process, trace, "fit epoch 1")
        os.kill(process.pid, signal.SIGINT)
        assert process.wait(timeout=120) != 0
        assert not list(tmp_path.glob("trace.sib*")), "a queued stage started after the stop"
        lines = len(read_trace(trace))
        time.sleep(1.0)
        assert len(read_trace(trace)) == lines, "nothing runs on after the pipeline ended"
        assert int(read_trace(trace)[-1].split()[-1]) < 39, "stopped before the end"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    (partial,) = home.stages.glob("*.partial")
    assert (partial / "checkpoint" / "state.pt").is_file()
    client = MlflowClient(home.tracking_uri)
    experiment = client.get_experiment_by_name("engine-test").experiment_id
    statuses = {
        r.data.tags.get(STAGE_TAG, "pipeline"): r.info.status
        for r in client.search_runs([experiment])
    }
    assert statuses == {"data": "FINISHED", "fit": "KILLED", "pipeline": "KILLED"}


@pytest.mark.slow
def test_failing_stage_is_marked_failed_and_siblings_finish(home, tmp_path):
    trace = str(tmp_path / "trace")
    stages = [
        Stage("data", make_dataset, DatasetConfig(trace=trace), kind="test.data"),
        Stage("bad", fit_regressor, FitConfig(trace=trace, fail=True), ("data",), kind=FIT),
        Stage("good", fit_regressor, FitConfig(trace=trace, epochs=2), ("data",), kind=FIT),
        Stage("after-bad", fit_regressor, FitConfig(trace=trace, epochs=1), ("bad",), kind=FIT),
    ]
    result = run_pipeline(stages, home=home, experiment="e", config={}, jobs=2)
    assert not result.ok
    status = {name: o.status for name, o in result.outcomes.items()}
    assert status == {
        "data": "finished",
        "bad": "failed",
        "good": "finished",
        "after-bad": "skipped",
    }
    runs = stage_runs(home, "e", result.run_id)
    assert runs["bad"].info.status == "FAILED"
    assert "boom: this stage is configured to fail" in runs["bad"].data.tags[ERROR_TAG]
    assert runs["good"].info.status == "FINISHED"
    parent = MlflowClient(home.tracking_uri).get_run(result.run_id)
    assert parent.info.status == "FAILED"

    retry = run_pipeline(stages[:3], home=home, experiment="e", config={})
    assert {n: o.status for n, o in retry.outcomes.items()} == {
        "data": "reused",
        "bad": "failed",
        "good": "reused",
    }


@pytest.mark.slow
def test_independent_stages_run_in_parallel(home, tmp_path):
    folder = tmp_path / "meet"
    folder.mkdir()
    stages = [
        Stage(
            name,
            rendezvous,
            RendezvousConfig(me=name, folder=str(folder), peers=["a", "b"], timeout=30),
            kind="test.rendezvous",
        )
        for name in ("a", "b")
    ]
    result = run_pipeline(stages, home=home, experiment="e", config={}, jobs=2)
    assert result.ok, {n: o.error for n, o in result.outcomes.items()}


@pytest.mark.slow
def test_mlflow_tracking_uri_overrides_the_home_database(home, tmp_path, monkeypatch):
    elsewhere = f"sqlite:///{tmp_path / 'server.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", elsewhere)
    monkeypatch.chdir(tmp_path)  # a bare sqlite store puts its artifacts under ./mlruns
    result = run_pipeline(
        two_stage_pipeline(str(tmp_path / "trace"), epochs=1),
        home=home,
        experiment="remote",
        config={},
    )
    assert result.ok
    assert not (home.root / "mlflow.db").exists()
    client = MlflowClient(elsewhere)
    runs = client.search_runs([client.get_experiment_by_name("remote").experiment_id])
    assert len(runs) == 3, "the parent and both stages are tracked at MLFLOW_TRACKING_URI"


def test_a_resumed_stage_logs_no_step_twice(home, tmp_path):
    """A kill after an epoch's metrics were logged and before its checkpoint: the resumed
    stage repeats that epoch, and the repeat is not logged again."""
    from workbench.pipeline.stage import StageContext
    from workbench.tracking import Tracker

    tracker = Tracker(home.create().tracking_uri, home.artifact_root)
    run_id = tracker.start_run(tracker.experiment("e"), "stage")

    def context() -> StageContext:
        return StageContext("stage", None, {}, tmp_path, tmp_path, run_id, tracker)

    first = context()
    for epoch in (0, 1):
        first.log_metrics({"loss": 1.0 - epoch / 10}, step=epoch)
    resumed = context()  # resumed from the checkpoint of epoch 0: epoch 1 runs again
    for epoch in (1, 2):
        resumed.log_metrics({"loss": 1.0 - epoch / 10, "new": 1.0}, step=epoch)
    assert [step for step, _ in tracker.metric_history(run_id, "loss")] == [0, 1, 2]
    assert [step for step, _ in tracker.metric_history(run_id, "new")] == [1, 2]


@pytest.mark.slow
def test_a_copied_home_writes_only_into_itself(home, tmp_path):
    """cp -r HOME COPY, then a pipeline in the copy: the original stays byte-identical, and
    the copy's runs, old and new, keep their artifacts in the copy."""
    import hashlib

    from workbench.home import Home

    trace = str(tmp_path / "trace")
    run_pipeline(two_stage_pipeline(trace, epochs=2), home=home, experiment="e", config={})

    def snapshot(root) -> dict[str, str]:
        return {
            str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest()
            for path in sorted(root.rglob("*"))
            if path.is_file()
        }

    before = snapshot(home.root)
    copy = Home.resolve(tmp_path / "copy")
    shutil.copytree(home.root, copy.root)
    result = run_pipeline(two_stage_pipeline(trace, epochs=3), home=copy, experiment="e", config={})
    assert result.ok
    assert snapshot(home.root) == before, "the original home changed"
    client = MlflowClient(copy.tracking_uri)
    experiment = client.get_experiment_by_name("e")
    assert experiment.artifact_location.startswith(copy.artifacts.as_uri())
    runs = client.search_runs([experiment.experiment_id])
    assert len(runs) >= 4 and all(
        r.info.artifact_uri.startswith(copy.artifacts.as_uri()) for r in runs
    )


def test_a_stage_waiting_on_its_lock_hears_who_holds_it(tmp_path, monkeypatch):
    import threading

    from workbench.pipeline import artifacts
    from workbench.pipeline.artifacts import StageFolder

    monkeypatch.setattr(artifacts, "LOCK_WAIT_REPORT_S", 0.3)
    folder = StageFolder(tmp_path, "0123456789abcdef")
    held, release = threading.Event(), threading.Event()

    def holder():
        with folder.lock():
            held.set()
            release.wait(10)

    thread = threading.Thread(target=holder)
    thread.start()
    held.wait(10)
    heard: list[tuple[str, float]] = []
    threading.Timer(1.0, release.set).start()
    with folder.lock(lambda who, seconds: heard.append((who, seconds))):
        pass
    thread.join()
    assert len(heard) >= 2 and all(
        who == f"pid {os.getpid()} on {socket.gethostname()}" for who, _ in heard
    )
    assert heard[0][1] < heard[-1][1] < 5


def _flip_first_byte(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(bytes([data[0] ^ 0xFF]) + data[1:])


DAMAGES = {  # of a finished stage's folder, and what the line that sets it aside says
    "truncated": (
        lambda folder: (folder / "manifest.json").write_text('{"identity": '),  # a full disk
        "no readable manifest",
    ),
    "missing": (lambda folder: (folder / "manifest.json").unlink(), "no readable manifest"),
    "not text": (
        lambda folder: (folder / "manifest.json").write_bytes(b"\xff\xfe"),
        "no readable manifest",
    ),
    "an output changed": (
        lambda folder: _flip_first_byte(folder / "weights.json"),
        "'weights.json' does not match its checksum",
    ),
    "an output deleted": (
        lambda folder: (folder / "weights.json").unlink(),
        "'weights.json' is missing",
    ),
}


@pytest.mark.slow
def test_a_damaged_finished_stage_is_set_aside_and_run_again(home, tmp_path, capfd):
    """Each damage of a finished stage in turn (its manifest, or an output file it lists):
    the next run sets the folder aside (kept, with one line saying why) and runs the stage
    again; what it needs is reused."""
    trace = tmp_path / "trace"
    stages = two_stage_pipeline(str(trace), epochs=1)
    identity = run_pipeline(stages, home=home, experiment="e", config={}).outcomes["fit"].identity
    for runs, (name, (damage, reason)) in enumerate(DAMAGES.items(), start=2):
        damage(home.stages / identity)
        again = run_pipeline(stages, home=home, experiment="e", config={})
        assert [o.status for o in again.outcomes.values()] == ["reused", "finished"], name
        assert read_trace(trace).count("fit epoch 0") == runs, name
        manifest = json.loads((home.stages / identity / "manifest.json").read_text())
        assert manifest["identity"] == identity, name
        said = capfd.readouterr().err
        assert f"damaged ({reason})" in said and "and the stage runs again" in said, name
    aside = sorted(home.stages.glob(f"{identity}.damaged-*"))
    assert len(aside) == len(DAMAGES)


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 2.0], ids=["as it starts", "while it imports"])
def test_ctrl_c_while_a_worker_starts_up_is_one_line_and_exit_130(delay, tmp_path):
    """Ctrl-C reaches the whole foreground group: the pipeline and the worker that is still
    importing torch and MLflow, or unpickling its first task (which imports the stage's
    code). No traceback, no dead pool: one line saying what stopped."""
    process = subprocess.Popen(
        [sys.executable, "-m", "workbench", "--home", str(tmp_path / "h"), "run-pipeline", "smoke"],
        cwd=REPO,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert process.stderr is not None
    for line in process.stderr:  # the first stage's worker has just been started
        if line.strip().startswith("running"):
            break
    time.sleep(delay)
    os.killpg(process.pid, signal.SIGINT)
    rest = process.stderr.read()
    assert process.wait(timeout=120) == 130, rest
    assert "Traceback" not in rest and "died" not in rest and "ignored" not in rest, rest
    said = [line.strip() for line in rest.splitlines() if line.strip()]
    assert said and said[-1].startswith("stopped: "), rest
    progress = ("running", "epoch", "finished")
    assert all(line.split()[0] in progress for line in said[:-1]), "the stop's one line"
    client = MlflowClient(Home(tmp_path / "h").tracking_uri)
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()])
    parents = {run.data.tags.get("mlflow.parentRunId") for run in runs}
    kept = [run for run in runs if run.data.tags.get("workbench.kind") == "pipeline"]
    assert all(run.info.run_id in parents for run in kept), "no pipeline run without a stage's"


HOME_DAMAGES = ("delete", "truncate", "garbage", "folder")
DAMAGEABLE = ("data/manifest.json", "fit/manifest.json", "fit.partial/run_id", "fit.partial/state")


def _damage(path: Path, how: str, garbage: bytes, keep: int) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif how != "truncate" or not path.exists():
        path.unlink(missing_ok=True)
    if how == "truncate" and path.exists():
        path.write_bytes(path.read_bytes()[:keep])
    elif how == "garbage":
        path.write_bytes(garbage)
    elif how == "folder":
        path.mkdir()


@pytest.mark.slow
@given(
    damages=st.lists(
        st.tuples(
            st.sampled_from(DAMAGEABLE),
            st.sampled_from(HOME_DAMAGES),
            st.binary(max_size=48),
            st.integers(0, 48),
        ),
        min_size=1,
        max_size=3,
    )
)
@example(damages=[("fit.partial/state", "folder", b"", 0)])  # once found by the fuzzer
@settings(
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    phases=[Phase.explicit, Phase.reuse, Phase.generate],  # no shrinking: minutes per example
)
def test_fuzzed_damage_to_a_home_is_recovered_or_named_in_one_line(damages, tmp_path_factory):
    """A finished pipeline whose last stage was then caught mid-run (its final folder gone, its
    ``.partial`` holding its run id), damaged at random: manifests, the run id and the
    checkpoint deleted, truncated, overwritten or replaced by a folder. The next run recovers
    (every stage reused or run again, under one MLflow run of its own identity), or fails the
    stage whose checkpoint is unreadable with one line naming the file and the fix."""
    import torch

    from workbench.home import Home
    from workbench.tracking import HASH_TAG

    root = tmp_path_factory.mktemp("damaged")
    home, trace = Home.resolve(root / "home"), root / "trace"
    stages = two_stage_pipeline(str(trace), epochs=2)
    first = run_pipeline(stages, home=home, experiment="e", config={}).outcomes
    fit = first["fit"].identity
    partial = home.stages / f"{fit}.partial"
    (partial / "checkpoint").mkdir(parents=True)
    (partial / "run_id").write_text(first["fit"].run_id)
    model = torch.nn.Linear(3, 1)  # the checkpoint of its first epoch, as fit_regressor's
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    checkpoint = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "epoch": 1}
    torch.save(checkpoint, partial / "checkpoint" / "state.pt")
    shutil.rmtree(home.stages / fit)
    names = {"data": first["data"].identity, "fit": fit}
    for target, how, garbage, keep in damages:
        stage, _, rest = target.partition("/")
        stage, dot, suffix = stage.partition(".")
        folder = home.stages / (names[stage] + dot + suffix)
        path = folder / ("checkpoint/state.pt" if rest == "state" else rest)
        if path.parent.is_dir():
            _damage(path, how, garbage, keep)

    again = run_pipeline(stages, home=home, experiment="e", config={}).outcomes
    for outcome in again.values():
        if outcome.status == "failed":  # only an unreadable checkpoint may stop a stage
            assert outcome.name == "fit" and "state.pt' cannot be read" in outcome.error
            assert "delete it to restart" in outcome.error and "\n" not in outcome.error
            continue
        assert outcome.status in ("reused", "finished"), (damages, outcome)
        manifest = json.loads((home.stages / outcome.identity / "manifest.json").read_text())
        assert manifest["identity"] == outcome.identity
        run = Tracker(home.tracking_uri, home.artifact_root).client.get_run(manifest["run_id"])
        assert run.data.tags[HASH_TAG] == outcome.identity, "the stage's own MLflow run"

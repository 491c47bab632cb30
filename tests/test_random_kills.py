"""The smoke pipeline SIGKILLed at random points of every kind of stage, again and again, then run
to its end: every stage finishes with the results of an uninterrupted run (equal arrays, networks
and curves; only clock readings differ), and no MLflow run holds a metric twice at one step."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from mlflow import MlflowClient

from tests.conftest import TINY_LIBRARY, read_trace, run_cli
from workbench.config import load_config
from workbench.home import Home
from workbench.pipeline import Stage, stage_identities, stage_order
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.pipeline.stages import train_task
from workbench.tracking import STAGE_TAG, initialise_store

pytestmark = pytest.mark.slow  # trains and kills whole pipelines (minutes)

REPO = Path(__file__).resolve().parent.parent

# The smoke profile at a budget of seconds per stage: short episodes, six epochs per task run
# (a kill is due after the first, leaving five for it to land in: with three left, HERLASE's
# took 0.23 s on a 2-core EPYC and ended inside the random delay on a faster CI machine),
# collections checkpointed every round, fits of many small epochs (each one logged).
TASK_EPOCHS = 6
OVERRIDES = [
    *TINY_LIBRARY,
    "skills.train.episode_length=10",
    "skills.train.cycles=1",
    "skills.collect.checkpoint_every=1",
    "skills.models.max_epochs=30",
    f"train.epochs={TASK_EPOCHS}",
    "train.episodes_per_epoch=2",
    "train.cycles=1",
    "train.updates_per_cycle=2",
    "train.eval_episodes=2",
    "train.episode_length=10",
    "experiments={}",
]
JOBS = 2  # every restart imports torch and MLflow once per worker: few workers
DELAY_S = 0.2  # the longest random wait from the moment a kill is due to the kill
MAX_KILLS = 12


def stage_kind(stage: Stage) -> str:
    """``train_skill``, ``collect_skill``, ``fit_skill``, ``time_search``, ``report_runs``, or
    ``train_task:METHOD`` (every method trains through code of its own)."""
    if stage.run is train_task:
        return f"train_task:{stage.tags['method']}"
    return stage.run.__name__


def start_pipeline(home: Home, log: Path, jobs: int = JOBS) -> subprocess.Popen:
    """``workbench run-pipeline smoke`` in a session of its own (its workers in its group)."""
    command = [sys.executable, "-m", "workbench", "--home", str(home.root), "run-pipeline"]
    return subprocess.Popen(
        [*command, "smoke", *OVERRIDES, "--jobs", str(jobs)],
        cwd=REPO,
        env={**os.environ, "COLUMNS": "200"},  # one progress line per event, none wrapped
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=log.open("w"),
    )


@dataclass
class Killer:
    """Kills the pipeline of a home at random points until the kills have left a stage of
    every kind unfinished (a ``.partial`` folder: a kill landed inside it)."""

    home: Home
    stages: list[Stage]
    rng: random.Random
    identities: dict[str, str] = field(init=False)
    kinds: dict[str, str] = field(init=False)
    unhit: set[str] = field(init=False)

    def __post_init__(self) -> None:
        self.identities = stage_identities(self.stages)
        self.kinds = {stage.name: stage_kind(stage) for stage in self.stages}
        self.unhit = set(self.kinds.values())

    def unfinished(self) -> list[str]:
        """Stages with a partial folder and no finished one."""
        return [
            name
            for name, identity in self.identities.items()
            if (self.home.stages / f"{identity}.partial").is_dir()
            and not (self.home.stages / identity / "manifest.json").is_file()
        ]

    def due(self, log: Path) -> bool:
        """A stage of a kind that no kill has hit runs (a partial folder of such a kind is this
        run's): a task run once past its first epoch, any other stage from its start."""
        words = [line.split() for line in read_trace(log)]
        past_first = {w[1] for w in words if w[:1] == ["epoch"] and w[3:4] == [f"1/{TASK_EPOCHS}"]}
        return any(
            self.kinds[name] in self.unhit
            and (not self.kinds[name].startswith("train_task:") or name in past_first)
            for name in self.unfinished()
        )

    def kill_somewhere(self, log: Path) -> None:
        """One run of the pipeline, SIGKILLed (with its workers) a random moment after a kill
        is due; the kinds of the stages it leaves unfinished are hit."""
        process = start_pipeline(self.home, log)
        deadline = time.monotonic() + 300
        try:
            while not self.due(log):
                assert process.poll() is None, f"ended unkilled: {self.unhit}\n{log.read_text()}"
                assert time.monotonic() < deadline, f"no stage of {self.unhit} ran"
                time.sleep(0.05)
            time.sleep(self.rng.uniform(0, DELAY_S))
        finally:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        self.unhit -= {self.kinds[name] for name in self.unfinished()}
        self.run_again_what_ended_unhit()

    def run_again_what_ended_unhit(self) -> None:
        """A finished stage of a kind no kill has hit (it ended inside the random delay, or
        beside the stage that made the kill due) is removed, so that a later run of the
        pipeline runs it again from its start and a kill can land inside it."""
        for name, identity in self.identities.items():
            finished = self.home.stages / identity
            if self.kinds[name] in self.unhit and (finished / "manifest.json").is_file():
                shutil.rmtree(finished)


def clock(key: str) -> bool:
    """Metrics that time something (wall clock, planning, the timing table): never equal twice."""
    return key.startswith(("time/", "timing/")) or key.endswith(
        ("wall_s", "plan_ms", "plan_s_per_episode")
    )


def plain(value: Any) -> Any:
    """A policy's or skill model's content with its tensors as arrays (compared nan-equal)."""
    if isinstance(value, dict):
        return {key: plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [plain(item) for item in value]
    return value.numpy() if isinstance(value, torch.Tensor) else value


def stage_results(home: Home) -> dict[str, dict[str, Any]]:
    """Per finished stage identity, what of it is deterministic: stage, config and metrics (the
    clock's left out) of its manifest, its arrays, networks and records' manifests; of the
    other files only the names (the report's tables and figures name runs, the timing table
    times)."""
    results = {}
    for folder in sorted(path.parent for path in home.stages.glob("*/manifest.json")):
        content: dict[str, Any] = {}
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            name = str(path.relative_to(folder))
            if path.name == "manifest.json":
                manifest = json.loads(path.read_text())
                metrics = {k: v for k, v in manifest["metrics"].items() if not clock(k)}
                content[name] = [manifest["stage"], manifest["config"], metrics]
            elif path.suffix == ".npz":
                with np.load(path, allow_pickle=False) as arrays:
                    content[name] = {key: arrays[key] for key in arrays.files}
            elif path.suffix == ".pt":
                content[name] = plain(torch.load(path, map_location="cpu", weights_only=True))
            elif path.suffix == ".json" and path.name != "timing.json":
                content[name] = json.loads(path.read_text())
            else:
                content[name] = "present"
        results[folder.name] = content
    return results


def curves(home: Home) -> dict[str, dict[str, list[tuple[int, float]]]]:
    """Per stage, the metric histories (the clock's left out) of the run that finished it."""
    client = MlflowClient(home.tracking_uri)
    found = {}
    for path in home.stages.glob("*/manifest.json"):
        manifest = json.loads(path.read_text())
        run = client.get_run(manifest["run_id"])
        found[manifest["stage"]] = {
            key: sorted((m.step, m.value) for m in client.get_metric_history(run.info.run_id, key))
            for key in run.data.metrics
            if not clock(key)
        }
    return found


def repeated_steps(home: Home) -> list[str]:
    """``stage: key@step`` for each metric that a run of the home logged twice at one step."""
    client = MlflowClient(home.tracking_uri)
    repeats = []
    for experiment in client.search_experiments():
        for run in client.search_runs([experiment.experiment_id]):
            label = run.data.tags.get(STAGE_TAG, "pipeline")
            for key in run.data.metrics:
                steps = [m.step for m in client.get_metric_history(run.info.run_id, key)]
                repeats += [f"{label}: {key}@{s}" for s in sorted(set(steps)) if steps.count(s) > 1]
    return repeats


def test_random_kills_of_every_stage_kind_resume_exactly(tmp_path, capsys):
    """The uninterrupted run goes on beside the kills, in a copy of the same new home."""
    stages = stage_order(build_stages(load_config(PipelineConfig, "smoke", OVERRIDES)))
    # one new home's database (its schema is seconds of work), copied for the uninterrupted run
    home = Home.resolve(tmp_path / "killed").create()
    initialise_store(home.tracking_uri)
    straight = Home.resolve(tmp_path / "straight")
    shutil.copytree(home.root, straight.root)
    uninterrupted = start_pipeline(straight, tmp_path / "straight.log", jobs=1)
    try:
        killer = Killer(home, stages, random.Random(20))
        for attempt in range(MAX_KILLS):
            killer.kill_somewhere(tmp_path / f"kill{attempt}.log")
            if not killer.unhit:
                break
        assert not killer.unhit, f"{MAX_KILLS} kills hit no stage of {killer.unhit}"
        args = ["--home", str(home.root), "run-pipeline", "smoke", *OVERRIDES, "--jobs", "2"]
        code, _, err = run_cli(args, capsys)
        assert code == 0, err
        assert uninterrupted.wait(timeout=300) == 0, (tmp_path / "straight.log").read_text()
    finally:
        if uninterrupted.poll() is None:
            os.killpg(uninterrupted.pid, signal.SIGKILL)
            uninterrupted.wait()

    assert not list(home.stages.glob("*.partial")), "every stage finished"
    expected = stage_results(straight)
    assert sorted(expected) == sorted(killer.identities.values())
    actual = stage_results(home)
    assert actual.keys() == expected.keys(), "the same stage identities"
    for identity, content in expected.items():
        np.testing.assert_equal(actual[identity], content, err_msg=identity)
    np.testing.assert_equal(curves(home), curves(straight))
    assert repeated_steps(home) == [], "no metric is logged twice at one step"


class Killed(BaseException):
    """Stands for a SIGKILL: nothing after the point it is raised at runs."""


def test_a_kill_between_a_stages_final_metrics_and_its_publish_logs_them_once(
    home, tmp_path, monkeypatch
):
    """The worker logs the metrics a stage returns (at step 0), then its output, then
    publishes it; a kill before the publish makes the resumed stage return them again."""
    from tests.engine_stages import DatasetConfig, make_dataset
    from workbench.pipeline.worker import StageJob, execute_stage
    from workbench.tracking import Tracker

    tracker = Tracker(home.create().tracking_uri, home.artifact_root)
    experiment = tracker.experiment("e")
    stage = Stage(
        "data", make_dataset, DatasetConfig(trace=str(tmp_path / "trace")), kind="test.data"
    )
    parent = tracker.start_run(experiment, "pipeline")
    job = StageJob(
        stage=stage,
        identity=stage.identity({}),
        inputs={},
        stages_root=home.stages,
        tracking_uri=home.tracking_uri,
        artifact_root=home.artifact_root,
        experiment_id=experiment,
        parent_run_id=parent,
    )

    def killed(*_: object) -> None:
        raise Killed

    with monkeypatch.context() as patched, pytest.raises(Killed):
        patched.setattr(Tracker, "log_artifacts", killed)
        execute_stage(job)
    killed_run = (home.stages / f"{job.identity}.partial" / "run_id").read_text()
    outcome = execute_stage(job)
    assert outcome.status == "finished" and outcome.run_id == killed_run, "the run resumed"
    assert [step for step, _ in tracker.metric_history(outcome.run_id, "samples")] == [0]


def test_a_run_resumed_from_its_last_checkpoint_returns_the_same_summary():
    """A kill after a run's last checkpoint and before its stage is published (a skill's
    final evaluation, the policy file, the artifacts): the resumed run trains no epoch and
    must return what the uninterrupted one returned."""
    from workbench.methods import train
    from workbench.rl.config import TrainConfig
    from workbench.rl.memory_context import InMemoryContext
    from workbench.run_config import TaskRunConfig

    budget = TrainConfig(
        epochs=1,
        episodes_per_epoch=2,
        cycles=1,
        updates_per_cycle=2,
        eval_episodes=2,
        episode_length=10,
    )
    run = TaskRunConfig(env="workbench/PickAndMove-v0", train=budget)
    ctx = InMemoryContext()
    summary = train(run, ctx).summary
    resumed = train(run, ctx).summary  # from the checkpoint of the last epoch
    assert {k: v for k, v in resumed.items() if not clock(k)} == {
        k: v for k, v in summary.items() if not clock(k)
    }

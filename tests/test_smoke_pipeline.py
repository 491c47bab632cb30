"""`workbench run-pipeline smoke` end to end through the real CLI: killed with SIGKILL in the
middle of a task run, rerun to completion (finished stages reused, the killed run resumed, no
artifact corrupted), reported, and reused whole by a third invocation."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
import torch
from mlflow import MlflowClient
from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID, MLFLOW_SOURCE_NAME, MLFLOW_USER

from tests.conftest import run_cli
from workbench.config import load_config
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.pipeline.stage import stage_label
from workbench.tracking import (
    EXPERIMENT_KIND,
    EXPERIMENT_KIND_TAG,
    KIND_TAG,
    STAGE_TAG,
    Tracker,
    initialise_store,
)

pytestmark = pytest.mark.slow  # trains and kills whole pipelines (minutes)


def _task_run_checkpointed(home, client: MlflowClient) -> bool:
    """Some task run (a `train/...` stage) has saved a checkpoint and is still running."""
    for partial in home.stages.glob("*.partial"):
        run_id = partial / "run_id"
        if (partial / "checkpoint" / "state.pt").is_file() and run_id.is_file():
            tags = client.get_run(run_id.read_text().strip()).data.tags
            if tags[STAGE_TAG].startswith("train/"):
                return True
    return False


def _finished_folders(home) -> dict[str, str]:
    """Stage name -> identity of every finished stage folder."""
    return {
        json.loads((folder / "manifest.json").read_text())["stage"]: folder.name
        for folder in home.stages.iterdir()
        if (folder / "manifest.json").is_file()
    }


def _stage_runs(client: MlflowClient, experiment: str, parent: str) -> list:
    runs = client.search_runs([experiment])
    return [r for r in runs if r.data.tags.get(MLFLOW_PARENT_RUN_ID) == parent]


def _latest_pipeline_run(client: MlflowClient, experiment: str) -> str:
    runs = client.search_runs([experiment], order_by=["attributes.start_time DESC"])
    return next(r.info.run_id for r in runs if r.data.tags.get(KIND_TAG) == "pipeline")


def test_smoke_pipeline_survives_sigkill_resumes_reports_and_is_reused(home, capsys):
    stages = {stage.name for stage in build_stages(load_config(PipelineConfig, "smoke"))}
    command = [sys.executable, "-m", "workbench", "--home", str(home.root)]
    log = home.root.parent / "killed-pipeline.log"
    # the database made once, under the home's lock, before this test's client and the
    # pipeline both open it (MLflow's own schema creation races)
    initialise_store(home.create().tracking_uri)
    process = subprocess.Popen(
        [*command, "run-pipeline", "smoke", "--jobs", "2"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=log.open("w"),
    )
    client = MlflowClient(home.tracking_uri)
    deadline = time.monotonic() + 600
    while not (home.stages.is_dir() and _task_run_checkpointed(home, client)):
        assert process.poll() is None, f"the pipeline ended before the kill: {log.read_text()}"
        assert time.monotonic() < deadline, "no task run reached its first checkpoint"
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)  # the pipeline and its worker processes
    process.wait()
    finished_before = _finished_folders(home)
    assert len(finished_before) < len(stages), "the kill landed before the end"

    code, _, err = run_cli(
        ["--home", str(home.root), "run-pipeline", "smoke", "--jobs", "2"], capsys
    )
    assert code == 0, err
    assert "resuming from checkpoint" in err, "the killed task run resumed"
    experiment = client.get_experiment_by_name("smoke").experiment_id
    second_parent = _latest_pipeline_run(client, experiment)
    second = _stage_runs(client, experiment, second_parent)
    reused = set(Tracker(home.tracking_uri).read_dict(second_parent, "reused.json"))
    assert reused == set(finished_before), "exactly the stages finished before the kill"
    assert {r.data.tags[STAGE_TAG] for r in second} == stages - reused, "reuse adds no run"
    assert {r.info.status for r in second} == {"FINISHED"}
    # MLflow's runs table reads as the terminal: short names, where each run came from
    assert client.get_experiment(experiment).tags[EXPERIMENT_KIND_TAG] == EXPERIMENT_KIND
    for run in second:
        assert run.info.run_name == stage_label(run.data.tags[STAGE_TAG])
        assert run.data.tags[MLFLOW_SOURCE_NAME] == "workbench" and run.data.tags[MLFLOW_USER]
    names = {r.info.run_name for r in second if r.data.tags[STAGE_TAG].startswith("train/")}
    assert names and not any(name.startswith("train/") for name in names), names
    assert _finished_folders(home).keys() == stages
    assert not list(home.stages.glob("*.partial")), "no partial result is left behind"
    for path in home.stages.rglob("*"):  # every artifact reads back, without pickle
        if path.suffix == ".pt":
            torch.load(path, map_location="cpu", weights_only=True)
        elif path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as arrays:
                [arrays[key] for key in arrays.files]
        elif path.suffix == ".json":
            json.loads(path.read_text())

    # the report stage's figures and tables: under the home, and on the pipeline's parent run
    parent = _latest_pipeline_run(client, experiment)
    logged = {a.path for a in client.list_artifacts(parent, "report")}
    expected = {"report/report.md", "report/success.png", "report/skill_sets.png"}
    assert expected | {"report/timing.csv", "report/curves.csv"} <= logged
    timing = pd.read_csv(home.root / "reports" / "smoke" / "timing.csv")
    assert list(timing["B"]) == [3] and (timing["plan s/episode"] > 0).all()

    code, _, err = run_cli(["--home", str(home.root), "report", "smoke"], capsys)
    assert code == 0, err
    folder = home.root / "reports" / "smoke"
    for figure in ("success.png", "skill_sets.png"):
        assert (folder / figure).stat().st_size > 10_000
    curves = pd.read_csv(folder / "curves.csv")
    main = curves[curves["figure"] == "main"]
    assert set(main["method"]) == {"her", "her_paramnoise", "pas-K1", "her_pas-K1", "herlase-K1"}
    assert (main.groupby("run_id")["epoch"].apply(list) == pd.Series([[1, 2]] * 5).values).all()
    sets = curves[curves["figure"] == "skill_sets"]
    assert set(sets["method"]) == {"herlase-K1", "herlase-K3"}, "one run shared with main"
    assert curves["run_id"].nunique() == 6

    code, _, err = run_cli(["--home", str(home.root), "run-pipeline", "smoke"], capsys)
    assert code == 0, err
    third_parent = _latest_pipeline_run(client, experiment)
    assert _stage_runs(client, experiment, third_parent) == [], "reuse adds no MLflow run"
    third = Tracker(home.tracking_uri).read_dict(third_parent, "reused.json")
    assert set(third) == stages, "the third invocation reuses all"

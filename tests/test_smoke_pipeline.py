"""`workbench run-pipeline smoke` end to end through the CLI: every stage, the report, reuse."""

from __future__ import annotations

import pandas as pd
from mlflow import MlflowClient

from tests.conftest import run_cli
from workbench.config import load_config
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.tracking import REUSED_FROM_TAG, STAGE_TAG


def test_smoke_pipeline_runs_every_stage_reports_and_is_reused(home, capsys):
    stages = {stage.name for stage in build_stages(load_config(PipelineConfig, "smoke"))}
    code, _, err = run_cli(
        ["--home", str(home.root), "run-pipeline", "smoke", "--jobs", "2"], capsys
    )
    assert code == 0, err
    client = MlflowClient(home.tracking_uri)
    experiment = client.get_experiment_by_name("smoke").experiment_id
    runs = [r for r in client.search_runs([experiment]) if STAGE_TAG in r.data.tags]
    assert {r.data.tags[STAGE_TAG] for r in runs} == stages
    assert {r.info.status for r in runs} == {"FINISHED"}

    code, _, err = run_cli(["--home", str(home.root), "report", "smoke"], capsys)
    assert code == 0, err
    folder = home.root / "reports" / "smoke"
    assert (folder / "success.png").stat().st_size > 10_000
    curves = pd.read_csv(folder / "curves.csv")
    assert set(curves["method"]) == {"her", "her_paramnoise", "pas-K1", "her_pas-K1", "herlase-K1"}
    assert (curves.groupby("run_id")["epoch"].apply(list) == pd.Series([[1, 2]] * 5).values).all()

    code, _, err = run_cli(["--home", str(home.root), "run-pipeline", "smoke"], capsys)
    assert code == 0, err
    again = [
        r
        for r in client.search_runs([experiment])
        if STAGE_TAG in r.data.tags and REUSED_FROM_TAG in r.data.tags
    ]
    assert {r.data.tags[STAGE_TAG] for r in again} == stages, "the second invocation reuses all"

"""The home's finished task runs, a row each: what ``workbench runs list`` prints, with the
names MLflow and the pipeline's summary show and the identities ``evaluate`` takes."""

from __future__ import annotations

from typing import Any

from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.stage_runs import tracked_run_id
from workbench.pipeline.stages import TASK_RUN_KIND
from workbench.run_config import TaskRunConfig
from workbench.tracking import Tracker

COLUMNS = ("experiment", "run", "task", "method", "seed", "final success", "identity", "run id")


def task_run_rows(home: Home) -> list[dict[str, Any]]:
    """Each finished task run of the cache: its MLflow experiment and run name (None where the
    home's store holds no run of it), task, line, seed, final test success, stage identity and
    MLflow run id; sorted by experiment, task, line and seed."""
    if not home.stages.is_dir():
        return []
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    experiments: dict[str, str] = {}
    rows = []
    for path in sorted(home.stages.iterdir()):
        folder = StageFolder(home.stages, path.name)
        if path.name.startswith(".") or not folder.is_finished():
            continue
        manifest = folder.manifest()
        if manifest.get("kind") != TASK_RUN_KIND:
            continue
        run = TaskRunConfig.model_validate(manifest["config"])
        run_id = tracked_run_id(folder, tracker)
        name = experiment = None
        if run_id is not None:
            info = tracker.client.get_run(run_id).info
            name = info.run_name
            if info.experiment_id not in experiments:
                found = tracker.client.get_experiment(info.experiment_id)
                experiments[info.experiment_id] = found.name
            experiment = experiments[info.experiment_id]
        rows.append(
            {
                "experiment": experiment,
                "run": name,
                "task": run.env,
                "method": run.label,
                "seed": run.seed,
                "final success": manifest.get("metrics", {}).get("final/test_success_rate"),
                "identity": path.name,
                "run id": run_id,
            }
        )
    return sorted(rows, key=lambda r: (r["experiment"] or "", r["task"], r["method"], r["seed"]))

"""Finished task runs as a bundle: exported from one home, imported into another with their
MLflow runs, so that a campaign run on several machines ends in one home and one report.

A run's bundle entry is its finished stage folder (policy, manifest, the recorded rollouts of
a few epochs: what ``report``, ``evaluate`` and the dashboard read) and ``mlflow-run.json``,
its MLflow run as the source store holds it: tags, params and every metric's history. Import
checks the bundle as ``skills import`` does (refused whole on any mismatch), puts the stage
folders into the cache under their identities, and recreates each run in the bundle's
experiment, its output logged as the run's artifacts. The new run's id is kept in the stage
folder's import record, where the report looks for it.
"""

from __future__ import annotations

import json
import re
import tempfile
from pathlib import Path
from typing import Any

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.bundle import (
    IMPORT_RECORD,
    ImportedStage,
    import_bundle,
    read_index,
    stage_folder_copy,
    write_bundle,
)
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.pipeline.stages import TASK_RUN_KIND
from workbench.rl.rollouts import ROLLOUT_NAME
from workbench.run_config import TaskRunConfig
from workbench.tracking import MLFLOW_PARENT_RUN_ID, MLFLOW_RUN_NAME, Tracker

BUNDLE_SUFFIX = ".tar.gz"
RUN_RECORD = "mlflow-run.json"
BUNDLE_KIND = "task-runs"
ROLLOUT_FILE = re.compile(f"rollouts/{ROLLOUT_NAME.pattern}")
IMPORTED_FROM_TAG = "workbench.imported_from"
HOME_RECORDS = (RUN_RECORD, IMPORT_RECORD)
"""Files an import adds beside a stage's own: a bundle writes its own, never lists them."""


def finished_task_runs(home: Home, config: PipelineConfig) -> dict[str, str]:
    """Stage name -> identity of the profile's task runs finished in ``home``."""
    stages = build_stages(config)
    identities = stage_identities(stage_order(stages))
    return {
        stage.name: identities[stage.name]
        for stage in stages
        if isinstance(stage.config, TaskRunConfig)
        and StageFolder(home.stages, identities[stage.name]).is_finished()
    }


def kept_epochs(epochs: list[int], keep: int) -> set[int]:
    """``keep`` epochs spread from the first to the last (all of them if fewer)."""
    if keep >= len(epochs):
        return set(epochs)
    if keep == 1:
        return {epochs[-1]}
    return {epochs[round(i * (len(epochs) - 1) / (keep - 1))] for i in range(keep)}


def export_runs(home: Home, config: PipelineConfig, path: Path, rollout_epochs: int = 3) -> dict:
    """Write the bundle of ``config``'s task runs finished in ``home`` to ``path``, each with
    the rollouts of ``rollout_epochs`` epochs (first to last); returns what it holds."""
    if not path.name.endswith(BUNDLE_SUFFIX):
        raise WorkbenchInputError(f"bundle path '{path}' must end in {BUNDLE_SUFFIX}")
    if not path.parent.is_dir():
        raise WorkbenchInputError(f"bundle path '{path}': folder '{path.parent}' does not exist")
    if rollout_epochs < 0:
        raise WorkbenchInputError(f"--rollout-epochs {rollout_epochs}: give 0 or more")
    runs = finished_task_runs(home, config)
    if not runs:
        raise WorkbenchInputError(
            f"no task run of profile experiment '{config.experiment}' (with these overrides) "
            f"is finished in {home.root}"
        )
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    with tempfile.TemporaryDirectory() as scratch:
        staged = Path(scratch)
        for name, identity in runs.items():
            source = home.stages / identity
            epochs = sorted(
                {int(m.group(1)) for p in source.rglob("*.npz") if (m := _rollout(source, p))}
            )
            keep = kept_epochs(epochs, rollout_epochs)

            def thin(file: Path, target: Path, source: Path = source, keep: set = keep) -> bool:
                if file.name in HOME_RECORDS and file.parent == source:
                    return True  # this home's records of an earlier import: skipped
                match = _rollout(source, file)
                return match is not None and int(match.group(1)) not in keep  # skipped

            stage_folder_copy(source, staged / identity, thin)
            record = run_record(tracker, StageFolder(home.stages, identity), name)
            (staged / identity / RUN_RECORD).write_text(json.dumps(record, sort_keys=True))
        about = {"bundle_kind": BUNDLE_KIND, "experiment": config.experiment}
        write_bundle(staged, runs, path, about)
    return {**about, "runs": len(runs), "bytes": path.stat().st_size}


def _rollout(folder: Path, file: Path) -> re.Match[str] | None:
    return ROLLOUT_FILE.fullmatch(file.relative_to(folder).as_posix())


def run_record(tracker: Tracker, folder: StageFolder, name: str) -> dict[str, Any]:
    """A stage's MLflow run as the store holds it (the parent pipeline's link left out): the
    run that produced it, or in a home that imported it the run the import recreated (with
    what was logged there since, such as ``report --by-start``'s results)."""
    run_id = tracked_run_id(folder, tracker)
    if run_id is None:
        raise WorkbenchInputError(
            f"task run '{name}' is finished, but its MLflow run {folder.manifest().get('run_id')}"
            f" is not in {tracker.tracking_uri}: export from the home that ran it"
        )
    run = tracker.client.get_run(run_id)
    return {
        "run_id": run_id,
        "tags": {k: v for k, v in run.data.tags.items() if k != MLFLOW_PARENT_RUN_ID},
        "params": dict(run.data.params),
        "metrics": {key: tracker.metric_history(run_id, key) for key in sorted(run.data.metrics)},
    }


def run_bundle_index(path: Path) -> dict[str, Any]:
    """The index of a bundle of task runs, checked: a one-line error for anything else (a
    skill bundle, a stage without its MLflow run)."""
    index = read_index(path)
    if index.get("bundle_kind") != BUNDLE_KIND or not isinstance(index.get("experiment"), str):
        raise WorkbenchInputError(
            f"bundle '{path}' is not one of task runs (written by 'workbench runs export')"
        )
    for name, entry in index["stages"].items():
        if RUN_RECORD not in entry["files"]:
            raise WorkbenchInputError(f"bundle '{path}': stage '{name}' lacks {RUN_RECORD}")
    return index


def import_runs(home: Home, path: Path) -> list[ImportedStage]:
    """Import a bundle of task runs: the stage folders into the cache (all or nothing), then
    each run into MLflow unless the home already has it there."""
    index = run_bundle_index(path)
    imported = import_bundle(path, home.create().stages, {TASK_RUN_KIND: TaskRunConfig})
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    experiment = tracker.experiment(index["experiment"])
    for stage in imported:
        folder = StageFolder(home.stages, stage.identity)
        if tracked_run_id(folder, tracker) is None:
            recreate_run(tracker, experiment, folder)
    return imported


def tracked_run_id(folder: StageFolder, tracker: Tracker) -> str | None:
    """The MLflow run of a finished stage in ``tracker``'s store: the one that produced it, or
    the one an import recreated; None when the store holds neither."""
    record = folder.final / IMPORT_RECORD
    candidates = [json.loads(record.read_text()).get("run_id")] if record.is_file() else []
    candidates.append(folder.manifest().get("run_id"))
    return next((r for r in candidates if r and tracker.run_exists(r)), None)


def recreate_run(tracker: Tracker, experiment: str, folder: StageFolder) -> str:
    record = json.loads((folder.final / RUN_RECORD).read_text())
    tags = dict(record["tags"])
    name = tags.pop(MLFLOW_RUN_NAME, folder.manifest()["stage"])
    run_id = tracker.start_run(experiment, name, {**tags, IMPORTED_FROM_TAG: record["run_id"]})
    tracker.log_params(run_id, record["params"])
    by_step: dict[int, dict[str, float]] = {}
    for key, history in record["metrics"].items():
        for step, value in history:
            by_step.setdefault(int(step), {})[key] = value
    for step in sorted(by_step):
        tracker.log_metrics(run_id, by_step[step], step)
    bundled = {folder.final / name for name in HOME_RECORDS}
    with tempfile.TemporaryDirectory() as scratch:  # the output as the worker logged it
        stage_folder_copy(folder.final, Path(scratch), lambda file, _: file in bundled)
        tracker.log_artifacts(run_id, Path(scratch), "output")
    tracker.finish(run_id)
    import_record = folder.final / IMPORT_RECORD
    about = json.loads(import_record.read_text()) if import_record.is_file() else {}
    import_record.write_text(json.dumps({**about, "run_id": run_id}, indent=2, sort_keys=True))
    return run_id

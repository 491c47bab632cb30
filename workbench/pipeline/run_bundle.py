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

import contextlib
import json
import re
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder, read_json, write_json
from workbench.pipeline.bundle import (
    IMPORT_RECORD,
    MAX_UNPACKED_BYTES,
    ImportedStage,
    UnpackedBundle,
    UnpackedStage,
    check_bundle_path,
    provenance,
    publish_stages,
    read_index,
    reading_bundle,
    stage_folder_copy,
    unpacked_bundle,
    write_bundle,
)
from workbench.pipeline.bundle_schema import BundleIndex, RunRecord, checked
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.pipeline.signature import trusted_signer
from workbench.pipeline.stage import stage_label
from workbench.pipeline.stage_runs import tracked_run_id
from workbench.pipeline.stages import TASK_RUN_KIND
from workbench.rl.rollouts import ROLLOUT_NAME
from workbench.run_config import TaskRunConfig
from workbench.tracking import (
    HASH_TAG,
    MLFLOW_GIT_COMMIT,
    MLFLOW_PARENT_RUN_ID,
    MLFLOW_SOURCE_NAME,
    MLFLOW_SOURCE_TYPE,
    MLFLOW_USER,
    STAGE_TAG,
    Tracker,
)

RUN_RECORD = "mlflow-run.json"
BUNDLE_KIND = "task-runs"
ROLLOUT_FILE = re.compile(f"rollouts/{ROLLOUT_NAME.pattern}")
IMPORTED_FROM_TAG = "workbench.imported_from"
IMPORT_TAG_PREFIX = "workbench.import."
IMPORT_STATE_TAG = f"{IMPORT_TAG_PREFIX}state"
"""``pending`` while an import's run waits for its stage folder to reach the cache."""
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
    check_bundle_path(path)
    if rollout_epochs < 0:
        raise WorkbenchInputError(f"--rollout-epochs {rollout_epochs}: give 0 or more")
    runs = finished_task_runs(home, config)
    if not runs:
        raise WorkbenchInputError(
            f"no task run of profile experiment '{config.experiment}' (with these overrides) "
            f"is finished in {home.root}"
        )
    about = write_run_bundle(home, runs, path, config.experiment, rollout_epochs)
    return {**about, "runs": len(runs), "bytes": path.stat().st_size}


def write_run_bundle(
    home: Home,
    runs: Mapping[str, str],
    path: Path,
    experiment: str,
    rollout_epochs: int | None = None,
) -> dict[str, Any]:
    """The bundle of finished stages (name -> identity) of ``home`` with their MLflow runs,
    each with the rollouts of ``rollout_epochs`` epochs (first to last; all with None);
    returns what its index says beside the stages."""
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    with tempfile.TemporaryDirectory() as scratch:
        staged = Path(scratch)
        for name, identity in runs.items():
            source = home.stages / identity
            epochs = sorted(
                {int(m.group(1)) for p in source.rglob("*.npz") if (m := _rollout(source, p))}
            )
            keep = kept_epochs(epochs, len(epochs) if rollout_epochs is None else rollout_epochs)

            def thin(file: Path, target: Path, source: Path = source, keep: set = keep) -> bool:
                if file.name in HOME_RECORDS and file.parent == source:
                    return True  # this home's records of an earlier import: skipped
                match = _rollout(source, file)
                return match is not None and int(match.group(1)) not in keep  # skipped

            stage_folder_copy(source, staged / identity, thin)
            record = run_record(tracker, StageFolder(home.stages, identity), name)
            (staged / identity / RUN_RECORD).write_text(json.dumps(record, sort_keys=True))
        about = {"bundle_kind": BUNDLE_KIND, "experiment": experiment}
        write_bundle(staged, runs, path, about)
    return about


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


def run_bundle_index(path: Path) -> BundleIndex:
    """The index of a bundle of task runs, checked: a one-line error for anything else (a
    skill bundle, a stage without its MLflow run)."""
    index = read_index(path)
    if index.bundle_kind != BUNDLE_KIND or index.experiment is None:
        raise WorkbenchInputError(
            f"bundle '{path}' is not one of task runs (written by 'workbench runs export')"
        )
    for name, entry in index.stages.items():
        if RUN_RECORD not in entry.files:
            raise WorkbenchInputError(f"bundle '{path}': stage '{name}' lacks {RUN_RECORD}")
    return index


def import_runs(
    home: Home,
    path: Path,
    max_bytes: int = MAX_UNPACKED_BYTES,
    trusted: Path | None = None,
) -> list[ImportedStage]:
    """Import a bundle of task runs (``runs export``'s) into its experiment, each run tagged
    from its own manifest; with ``trusted`` (an allowed-signers file) only a bundle signed by
    a key it lists."""
    index = run_bundle_index(path)
    signer = trusted_signer(path, trusted) if trusted is not None else None
    assert index.experiment is not None  # run_bundle_index: a task-run bundle names one
    return import_run_bundle(
        home,
        path,
        {TASK_RUN_KIND: TaskRunConfig},
        index.experiment,
        _task_run_tags,
        max_bytes=max_bytes,
        signer=signer,
    )


def read_run_record(path: Path, stage: UnpackedStage) -> RunRecord:
    """The unpacked stage's MLflow record (``mlflow-run.json``), checked against its schema."""
    with reading_bundle(path):
        document = json.loads((stage.folder / RUN_RECORD).read_text(encoding="utf-8"))
    what = f"bundle '{path}': the MLflow record of '{stage.name}'"
    record: RunRecord = checked(RunRecord, document, what)
    return record


def _task_run_tags(stage: UnpackedStage) -> dict[str, str]:
    assert isinstance(stage.config, TaskRunConfig)
    return stage.config.tags()


def import_run_bundle(
    home: Home,
    path: Path,
    configs: Mapping[str, type[BaseModel]],
    experiment_name: str,
    tags_of: Callable[[UnpackedStage], Mapping[str, str]],
    *,
    parent_run_id: str | None = None,
    max_bytes: int = MAX_UNPACKED_BYTES,
    signer: str | None = None,
    locked: bool = False,
) -> list[ImportedStage]:
    """Import a bundle of stages with their MLflow runs as one transaction: everything it
    holds is checked first (the stages as ``skills import`` checks them, of the kinds of
    ``configs``, each MLflow record against its schema); then each run the home lacks is made
    anew in ``experiment_name`` from the record and its stage folder, tagged by ``tags_of``
    the stage (never from the record), and only then are the folders moved into the cache.
    Any failure on the way deletes the runs it made and leaves the cache as it was."""
    with unpacked_bundle(path, home.create().stages, configs, max_bytes, signer) as bundle:
        records = {stage.name: read_run_record(path, stage) for stage in bundle.stages}
        tracker = Tracker(home.tracking_uri, home.artifact_root)
        discard_abandoned_imports(tracker)
        experiment = tracker.experiment(experiment_name)
        created: dict[str, str] = {}
        try:
            for stage in bundle.stages:
                folder = StageFolder(home.stages, stage.identity)
                present = folder.is_finished()
                if present and tracked_run_id(folder, tracker) is not None:
                    continue
                record = records[stage.name]
                created[stage.name] = start_imported_run(
                    tracker, experiment, bundle, stage, record, tags_of(stage), parent_run_id
                )
                fill_imported_run(tracker, created[stage.name], stage, record)
                if present:  # an earlier import's stage whose run is gone: named anew
                    _name_run(folder.final, created[stage.name])
            imported = [
                ImportedStage(
                    stage.name,
                    stage.identity,
                    "run restored"
                    if stage.name in created and stage.status == "already present"
                    else stage.status,
                    created.get(stage.name),
                )
                for stage in publish_stages(
                    bundle,
                    home.stages,
                    {name: {"run_id": r} for name, r in created.items()},
                    locked,
                )
            ]
        except BaseException:
            for run_id in created.values():
                with contextlib.suppress(Exception):  # the store itself may be what failed
                    tracker.delete(run_id)
            raise
        for run_id in created.values():
            tracker.set_tags(run_id, {IMPORT_STATE_TAG: "done"})
            tracker.finish(run_id)
    return imported


def _name_run(stage_folder: Path, run_id: str) -> None:
    record = stage_folder / IMPORT_RECORD
    about = read_json(record) if record.is_file() else {}
    write_json(record, {**(about if isinstance(about, dict) else {}), "run_id": run_id})


KEPT_SOURCE_TAGS = (MLFLOW_GIT_COMMIT, MLFLOW_USER, MLFLOW_SOURCE_NAME, MLFLOW_SOURCE_TYPE)


def start_imported_run(
    tracker: Tracker,
    experiment: str,
    bundle: UnpackedBundle,
    stage: UnpackedStage,
    record: RunRecord,
    identifying: Mapping[str, str],
    parent_run_id: str | None = None,
) -> str:
    """A new MLflow run for an imported stage, left RUNNING and tagged as a pending import
    until its stage folder is in the cache: identified by its name and identity and the
    ``identifying`` tags (task, method, seed: derived from the validated stage, never read off
    the record), with the record's source tags and the bundle's provenance."""
    tags = {
        **{k: v for k, v in record.tags.items() if k in KEPT_SOURCE_TAGS},
        STAGE_TAG: stage.name,
        HASH_TAG: stage.identity,
        **identifying,
        IMPORTED_FROM_TAG: record.run_id,
        IMPORT_STATE_TAG: "pending",
        **{f"{IMPORT_TAG_PREFIX}{key}": str(value) for key, value in provenance(bundle).items()},
    }
    return tracker.start_run(experiment, stage_label(stage.name), tags, parent_run_id)


def fill_imported_run(tracker: Tracker, run_id: str, stage: UnpackedStage, record: RunRecord):
    """The record's params and metric histories, and the stage's output as its artifacts."""
    tracker.log_params(run_id, record.params)
    by_step: dict[int, dict[str, float]] = {}
    for key, history in record.metrics.items():
        for step, value in history:
            by_step.setdefault(step, {})[key] = value
    for step in sorted(by_step):
        tracker.log_metrics(run_id, by_step[step], step)
    bundled = {stage.folder / name for name in HOME_RECORDS}
    with tempfile.TemporaryDirectory() as scratch:  # the output as the worker logged it
        stage_folder_copy(stage.folder, Path(scratch), lambda file, _: file in bundled)
        tracker.log_artifacts(run_id, Path(scratch), "output")


def discard_abandoned_imports(tracker: Tracker) -> list[str]:
    """Delete the runs of imports killed before their stages reached the cache (left RUNNING,
    tagged pending, by a process of this host that is gone): the next import makes them anew."""
    return tracker.delete_runs_of_dead_processes(IMPORT_STATE_TAG, "pending")

"""Which MLflow run a finished stage of the cache belongs to."""

from __future__ import annotations

from workbench.pipeline.artifacts import StageFolder, read_json
from workbench.pipeline.bundle import IMPORT_RECORD
from workbench.tracking import RUN_ID, Tracker


def recorded_run_id(folder: StageFolder) -> str | None:
    """The run a finished stage's folder names as its own: for an imported stage (a bundle,
    or a cluster's result) the run its import created in this home, else the one that
    produced it; None when neither record names a run id."""
    record = folder.final / IMPORT_RECORD
    try:
        about = read_json(record) if record.is_file() else folder.manifest()
    except (OSError, ValueError):  # an import record damaged by hand: no run
        return None
    candidate = about.get("run_id") if isinstance(about, dict) else None
    return candidate if isinstance(candidate, str) and RUN_ID.fullmatch(candidate) else None


def tracked_run_id(folder: StageFolder, tracker: Tracker) -> str | None:
    """``recorded_run_id`` where ``tracker``'s store holds it: tagged with the stage's identity
    and not deleted (a manifest that names some other run of the home never binds the stage
    to it); None otherwise."""
    candidate = recorded_run_id(folder)
    if candidate is None:
        return None
    return candidate if tracker.run_of_stage(candidate, folder.identity) else None

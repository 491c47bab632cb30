"""Which MLflow run a finished stage of the cache belongs to."""

from __future__ import annotations

from workbench.pipeline.artifacts import StageFolder, read_json
from workbench.pipeline.bundle import IMPORT_RECORD
from workbench.tracking import RUN_ID, Tracker


def tracked_run_id(folder: StageFolder, tracker: Tracker) -> str | None:
    """The MLflow run of a finished stage in ``tracker``'s store: for an imported stage the
    run its import created, else the one that produced it; None when the store holds neither.
    The run must be tagged with the stage's identity and not deleted: a manifest that names
    some other run of the home never binds the stage to it."""
    record = folder.final / IMPORT_RECORD
    try:
        about = read_json(record) if record.is_file() else folder.manifest()
    except (OSError, ValueError):  # an import record damaged by hand: no run
        return None
    candidate = about.get("run_id") if isinstance(about, dict) else None
    if not isinstance(candidate, str) or not RUN_ID.fullmatch(candidate):
        return None
    return candidate if tracker.run_of_stage(candidate, folder.identity) else None

"""What a bundle may hold, as pydantic schemas with bounds: its index (``bundle.json``), each
stage's manifest and each task run's MLflow record (``mlflow-run.json``).

A bundle comes from another machine, and from another person: every field an import reads is
checked here before anything is written, so that a malformed or hostile value is one line,
never a traceback after the cache or the tracking store has changed. The bounds are the
workbench's own limits (MLflow's per-value limits, the widest real bundle with room to spare),
not hope.
"""

from __future__ import annotations

from pathlib import PurePosixPath
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictInt, StrictStr

from workbench.config import check_experiment_name, validate
from workbench.errors import WorkbenchInputError

IDENTITY = r"^[0-9a-f]{16}$"
SHA256 = r"^[0-9a-f]{64}$"
RUN_ID = r"^[0-9a-f]{32}$"
MAX_FILES_PER_STAGE = 10_000
MAX_STAGES = 1_000
MAX_FILE_BYTES = 1 << 40
MAX_NAME = 500
"""A stage name, a file's relative path, a metric or param key (MLflow: 250 for keys)."""
MAX_TAG_VALUE = 5_000
MAX_PARAM_VALUE = 6_000
"""MLflow's own limits for a tag's and a param's value (8,000 and 6,000 characters)."""
MAX_METRICS = 2_000
MAX_HISTORY = 100_000
MAX_STEP = 1_000_000_000
"""A metric's step: an epoch, at most an env step count; far inside SQLite's 64 bits."""


def _printable(text: str) -> str:
    if not text.isprintable():
        raise ValueError(f"{text[:40]!r} holds control characters")
    return text


def _relative_path(text: str) -> str:
    parts = PurePosixPath(text).parts
    if not text or text.startswith("/") or any(p in ("", ".", "..") for p in parts):
        raise ValueError(f"{text[:80]!r} is no relative path inside the stage's folder")
    return _printable(text)


Name = Annotated[StrictStr, Field(min_length=1, max_length=MAX_NAME), AfterValidator(_printable)]
RelativePath = Annotated[StrictStr, Field(max_length=MAX_NAME), AfterValidator(_relative_path)]
Identity = Annotated[StrictStr, Field(pattern=IDENTITY)]


class _Record(BaseModel):
    """A bundle's record: bounded, strict types (no "1" for 1), no unknown keys."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=True)


class ListedFile(_Record):
    bytes: StrictInt = Field(ge=0, le=MAX_FILE_BYTES)
    sha256: StrictStr = Field(pattern=SHA256)


class StageEntry(_Record):
    identity: Identity
    files: dict[RelativePath, ListedFile] = Field(min_length=1, max_length=MAX_FILES_PER_STAGE)


class BundleIndex(_Record):
    """``bundle.json``. The provenance fields (host, workbench version) are of bundles written
    since they were added; older bundles, the shipped ones among them, lack them."""

    model_config = ConfigDict(extra="allow")  # a kind's own fields: a library's config, ...
    format: StrictInt
    created: Annotated[StrictStr, Field(max_length=40), AfterValidator(_printable)]
    stages: dict[Name, StageEntry] = Field(min_length=1, max_length=MAX_STAGES)
    bundle_kind: Annotated[StrictStr, Field(max_length=40)] | None = None
    experiment: Annotated[StrictStr, AfterValidator(check_experiment_name)] | None = None
    host: Annotated[StrictStr, Field(max_length=255), AfterValidator(_printable)] | None = None
    workbench_version: Annotated[StrictStr, Field(max_length=40)] | None = None

    def listed_bytes(self) -> int:
        return sum(f.bytes for entry in self.stages.values() for f in entry.files.values())


class StageManifest(_Record):
    """A finished stage's ``manifest.json`` as the pipeline writes it; ``config`` is checked
    against the stage kind's own model by the importer."""

    stage: Name
    identity: Identity
    kind: Name
    schema_: StrictInt = Field(alias="schema", ge=0, le=1_000)
    config: dict[str, Any]
    inputs: dict[Name, Name] = Field(max_length=100)
    run_id: Annotated[StrictStr, Field(pattern=RUN_ID)] | None = None
    metrics: dict[Name, float | None] = Field(max_length=MAX_METRICS)
    seconds: float = Field(ge=0)
    host: Annotated[StrictStr, Field(max_length=255), AfterValidator(_printable)]
    pid: StrictInt = Field(ge=0, le=1 << 32)
    files: dict[RelativePath, ListedFile] | None = Field(None, max_length=MAX_FILES_PER_STAGE)


Step = Annotated[StrictInt, Field(ge=0, le=MAX_STEP)]
TagValue = Annotated[StrictStr, Field(max_length=MAX_TAG_VALUE)]


class RunRecord(_Record):
    """A task run's MLflow run as ``runs export`` wrote it (``mlflow-run.json``). Its tags are
    the exporting home's: the importer keeps them only as provenance, and derives the tags
    that identify the run from the stage's validated manifest."""

    run_id: Annotated[StrictStr, Field(pattern=RUN_ID)]
    tags: dict[Name, TagValue] = Field(max_length=200)
    params: dict[Name, Annotated[StrictStr, Field(max_length=MAX_PARAM_VALUE)]] = Field(
        max_length=2_000
    )
    metrics: dict[Name, list[tuple[Step, float]]] = Field(max_length=MAX_METRICS)

    def points(self) -> int:
        return sum(len(history) for history in self.metrics.values())


def checked(model: type[BaseModel], document: Any, what: str) -> Any:
    """``document`` validated against ``model``, or a one-line error naming ``what``."""
    if not isinstance(document, dict):
        raise WorkbenchInputError(f"{what} is not a JSON object")
    try:
        value = validate(model, document)
    except WorkbenchInputError as error:
        raise WorkbenchInputError(f"{what} is not valid: {error}") from None
    if isinstance(value, RunRecord) and value.points() > MAX_HISTORY:
        raise WorkbenchInputError(f"{what} holds over {MAX_HISTORY:,} metric points")
    return value

"""The one module that talks to MLflow.

Layout a user can browse: one experiment per profile; one parent run per pipeline invocation;
one nested run per stage, tagged with its stage name, identity hash and, where they apply, task,
method, seed and skill set, so that MLflow's chart view compares methods directly.

Every call names its run explicitly (no global active run), so the pipeline process and its
worker processes can log to different runs of the same store at once.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import getpass
import logging
import os
import re
import signal
import socket
import subprocess
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from mlflow import MlflowClient
from mlflow.entities import Metric, Param, RunTag
from mlflow.utils.mlflow_tags import (
    MLFLOW_GIT_COMMIT,
    MLFLOW_PARENT_RUN_ID,
    MLFLOW_RUN_NAME,
    MLFLOW_SOURCE_NAME,
    MLFLOW_SOURCE_TYPE,
    MLFLOW_USER,
)

from workbench.errors import WorkbenchInputError, first_line
from workbench.files import pid_alive
from workbench.redaction import redacted

STAGE_TAG = "workbench.stage"
HASH_TAG = "workbench.hash"
KIND_TAG = "workbench.kind"
ERROR_TAG = "workbench.error"
REUSED_FROM_TAG = "workbench.reused_from"  # reuse records of earlier versions (read only)
REUSED_COUNT_TAG = "workbench.reused"  # on a pipeline's run: how many stages it reused
NO_OP_TAG = "workbench.no_op"  # on a pipeline's run that ran nothing: its invocation's digest
HOST_TAG = "workbench.host"
PID_TAG = "workbench.pid"
PIPELINE_KIND = "pipeline"
RUN_ID = re.compile(r"[0-9a-f]{32}")
"""An MLflow run id."""
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"
"""What the experiment holds, for MLflow's UI; MLflow 3.18's UI reads it only where its
workflow switch is off, so ``ui_url`` asks for the view too."""
UI_PORT = 5000
"""``mlflow ui``'s default port."""


def ui_url(experiment_id: str, tracking_uri: str) -> str:
    """The MLflow UI's page of an experiment's runs. MLflow 3.18's UI opens in its GenAI view
    (traces, a setup wizard) unless the page's URL asks for ``workflowType=machine_learning``,
    which its links then keep; a fresh browser has no stored choice. A tracking server's own
    address; for a local store, ``mlflow ui``'s default."""
    server = tracking_uri.rstrip("/") if tracking_uri.startswith(("http://", "https://")) else None
    base = server or f"http://127.0.0.1:{UI_PORT}"
    return f"{base}/#/experiments/{experiment_id}?workflowType=machine_learning"


# MLflow's documented per-request limits for log_batch.
_MAX_PARAMS_PER_BATCH = 100
_MAX_METRICS_PER_BATCH = 1000
_MAX_ERROR_LENGTH = 5000

# MLflow prints "View run ... at: URL" for a tracking server, password and all: the workbench
# prints its own line, redacted
os.environ.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")

for _noisy in ("mlflow", "alembic"):
    logging.getLogger(_noisy).setLevel(logging.WARNING)
# logs a database error's whole traceback before raising it: the CLI says it in one line
logging.getLogger("mlflow.store.db.utils").setLevel(logging.CRITICAL)


@functools.cache
def source_tags() -> dict[str, str]:
    """MLflow's standard tags of where a run came from: the user, the workbench as its source
    and, in a git checkout, the commit of the workbench's code."""
    tags = {MLFLOW_SOURCE_NAME: "workbench", MLFLOW_SOURCE_TYPE: "LOCAL"}
    with contextlib.suppress(Exception):  # no user name in the password database
        tags[MLFLOW_USER] = getpass.getuser()
    package = Path(__file__).resolve().parent
    with contextlib.suppress(OSError, subprocess.SubprocessError):  # no git, no checkout
        done = subprocess.run(
            ["git", "-C", str(package), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        top, _, commit = done.stdout.strip().partition("\n")
        # the workbench's own checkout, not a repository it was installed inside
        if done.returncode == 0 and Path(top).resolve() / "workbench" == package:
            tags[MLFLOW_GIT_COMMIT] = commit
    return tags


def flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"train": {"epochs": 5}}`` -> ``{"train.epochs": 5}``."""
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def _chunks(items: list[Any], size: int) -> Iterator[list[Any]]:
    for start in range(0, len(items), size):
        yield items[start : start + size]


def _now_ms() -> int:
    return int(time.time() * 1000)


REACH_TIMEOUT_S = 10
API_TIMEOUT_S = 20
"""How long the probe waits for the tracking store's API to answer one real request."""
DATABASE_SCHEMES = ("postgresql", "mysql", "mssql", "oracle")


@functools.cache
def check_reachable(tracking_uri: str) -> None:
    """A tracking store that does not answer is a one-line input error within seconds (MLflow
    itself retries for minutes), naming it without its password: a server must answer
    ``/health`` and then one real API request, a database must take a connection."""
    try:
        parts = urllib.parse.urlsplit(tracking_uri)
    except ValueError as error:
        raise WorkbenchInputError(
            f"MLflow tracking URI '{redacted(tracking_uri)}' is malformed ({error}); check "
            "MLFLOW_TRACKING_URI"
        ) from None
    if parts.scheme.partition("+")[0] in DATABASE_SCHEMES:
        check_database_reachable(tracking_uri)
    if parts.scheme not in ("http", "https"):
        return
    host = parts.netloc.rpartition("@")[2]
    base = parts.path.rstrip("/")
    health = urllib.parse.urlunsplit((parts.scheme, host, base + "/health", "", ""))
    try:
        urllib.request.urlopen(health, timeout=REACH_TIMEOUT_S).close()
    except urllib.error.HTTPError as error:
        if error.code == 404:  # every MLflow server answers /health; a 401 or 403 is a proxy
            raise WorkbenchInputError(
                f"{redacted(tracking_uri)} answers, but is no MLflow tracking server (HTTP 404 "
                "at /health); check MLFLOW_TRACKING_URI"
            ) from None
    except (OSError, ValueError) as error:
        reason = getattr(error, "reason", error)
        raise WorkbenchInputError(
            f"MLflow tracking server {redacted(tracking_uri)} cannot be reached "
            f"({type(reason).__name__}: {reason}); check MLFLOW_TRACKING_URI"
        ) from None
    query = urllib.parse.urlencode({"max_results": 1})
    api = urllib.parse.urlunsplit(
        (parts.scheme, host, base + "/api/2.0/mlflow/experiments/search", query, "")
    )
    try:
        urllib.request.urlopen(api, timeout=API_TIMEOUT_S).close()
    except urllib.error.HTTPError:  # an answer (401 without the password, say): it serves
        return
    except (OSError, ValueError) as error:
        reason = getattr(error, "reason", error)
        raise WorkbenchInputError(
            f"MLflow tracking server {redacted(tracking_uri)} answers /health but not its API "
            f"within {API_TIMEOUT_S} s ({type(reason).__name__}: {reason}); check the server"
        ) from None


def check_database_reachable(tracking_uri: str) -> None:
    """A database tracking URI (``postgresql://...``) takes one connection within
    ``API_TIMEOUT_S``, or one line: MLflow's own store retries a refused login for minutes and
    ends in a long traceback."""
    import sqlalchemy

    url = tracking_uri
    if url.startswith("postgresql://"):  # SQLAlchemy's default driver is psycopg2's
        url = "postgresql+psycopg" + url.removeprefix("postgresql")
    arguments = {"connect_timeout": API_TIMEOUT_S} if url.startswith("postgresql") else {}
    try:
        engine = sqlalchemy.create_engine(url, connect_args=arguments)
        try:
            with engine.connect():
                pass
        finally:
            engine.dispose()
    except Exception as error:  # the driver's, SQLAlchemy's: a wrong password, no server
        raise WorkbenchInputError(
            f"MLflow tracking database {redacted(tracking_uri)} cannot be opened "
            f"({type(error).__name__}: {first_line(error, 200)}); check MLFLOW_TRACKING_URI"
        ) from None


def sqlite_database(tracking_uri: str) -> Path | None:
    """The database file of a local sqlite tracking URI (None for any other store)."""
    if not tracking_uri.startswith("sqlite:///"):
        return None
    return Path(urllib.parse.unquote(tracking_uri.removeprefix("sqlite:///")))


@functools.cache
def initialise_store(tracking_uri: str) -> None:
    """Create a local sqlite store's schema under a file lock: MLflow's own schema creation
    races when two processes open a new home at once (``_alembic_tmp_experiments``)."""
    database = sqlite_database(tracking_uri)
    if database is None:
        return
    lock = database.with_name(database.name + ".lock")
    check_database_files(database, lock)
    try:
        database.parent.mkdir(parents=True, exist_ok=True)
        with open(lock, "w") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            if drop_abandoned_migration_tables(database) and not holds_runs(database):
                # a new home's schema creation killed half-way, which may not restart (a
                # revision's column already added): nothing in it to keep, so made anew
                os.replace(database, database.with_name(f"{database.name}.cut-{time.time():.0f}"))
            open_schema(tracking_uri)
            follow_moved_home(database)
    except Exception as error:  # sqlite's, SQLAlchemy's, MLflow's or the file system's
        reason = f"{type(error).__name__}: {first_line(error)}"
        if "locked" in reason:
            fix = "another process holds it: wait for it to finish, or stop it"
        else:
            fix = f"check that {database.parent} can be written, or move the database aside"
        raise WorkbenchInputError(
            f"the home's MLflow database '{database}' cannot be opened ({reason}); {fix}"
        ) from None


def open_schema(tracking_uri: str) -> None:
    """MLflow's store opened once: a new database's schema created, an old one's migrated.
    A Ctrl-C meanwhile waits for it to finish (a migration cut short breaks the home)."""
    with signals_held(signal.SIGINT):
        MlflowClient(tracking_uri).search_experiments(max_results=1)


def holds_runs(database: Path) -> bool:
    """Whether the home's database records any run (unreadable: taken to hold some)."""
    import sqlite3

    try:
        with contextlib.closing(sqlite3.connect(database)) as connection:
            tables = {n for (n,) in connection.execute("SELECT name FROM sqlite_master")}
            return "runs" in tables and bool(connection.execute("SELECT 1 FROM runs").fetchone())
    except sqlite3.Error:
        return True


@contextlib.contextmanager
def signals_held(*signals: int) -> Iterator[None]:
    """Delivered only once the block ends: a Ctrl-C during MLflow's schema creation (a few
    seconds on a new home) waits for it to finish, then stops the command as always."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signal.pthread_sigmask(signal.SIG_BLOCK, signals)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, signals)


MIGRATION_TABLE_PREFIX = "_alembic_tmp_"


def drop_abandoned_migration_tables(database: Path) -> list[str]:
    """The temporary tables of an MLflow schema migration that a kill cut short: with them
    every later opening fails ("table _alembic_tmp_experiments already exists"). Once they
    are dropped a migration cut between its statements starts again; one cut inside a
    revision that had already added a column does not, so a new home's database (no run in
    it) is set aside and made anew by ``initialise_store``. Called under the home's database
    lock, so no migration is running. Returns the tables dropped."""
    import sqlite3

    if not database.is_file() or not database.stat().st_size:
        return []
    with contextlib.closing(sqlite3.connect(database)) as connection, connection:
        tables = [
            name
            for (name,) in connection.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND substr(name, 1, ?) = ?",
                (len(MIGRATION_TABLE_PREFIX), MIGRATION_TABLE_PREFIX),
            )
        ]
        for table in tables:
            connection.execute(f'DROP TABLE "{table}"')
    return tables


SQLITE_HEADER = b"SQLite format 3\x00"


def check_database_files(database: Path, lock: Path) -> None:
    """The home's database and its lock are files (or not there yet), the database an SQLite
    one: else one line naming the path and the fix, before MLflow opens it. The finished stages
    under the home's ``stages/`` do not depend on it."""
    for path in (database, lock):
        if path.exists() and not path.is_file():
            raise WorkbenchInputError(
                f"'{path}' is not a file (a folder?): move it aside, and a new one is made"
            )
    if database.is_file() and database.stat().st_size:
        with open(database, "rb") as handle:
            header = handle.read(len(SQLITE_HEADER))
        if header != SQLITE_HEADER:
            raise WorkbenchInputError(
                f"the home's MLflow database '{database}' is not an SQLite database (damaged?): "
                "move it aside, and a new, empty one is made; the finished stages are kept"
            )


ROOT_RECORD = "mlflow.root"


def follow_moved_home(database: Path) -> None:
    """MLflow stores absolute artifact locations. A home copied or moved elsewhere would go on
    writing into the original's ``mlartifacts/``: the folder the database was last opened in
    is recorded beside it, and when it differs, the locations of experiments and runs under
    the old home's ``mlartifacts/`` are rewritten to the new one's (the copy's files are
    there)."""
    import sqlite3

    root = database.parent.resolve()
    record = root / ROOT_RECORD
    previous = record.read_text().strip() if record.is_file() else None
    if previous is not None and previous != str(root):
        old = (Path(previous) / "mlartifacts").as_uri() + "/"
        new = (root / "mlartifacts").as_uri() + "/"
        with contextlib.closing(sqlite3.connect(database)) as connection, connection:
            for table, column in (("experiments", "artifact_location"), ("runs", "artifact_uri")):
                connection.execute(
                    f"UPDATE {table} SET {column} = ? || substr({column}, ?) "
                    f"WHERE substr({column}, 1, ?) = ?",
                    (new, len(old) + 1, len(old), old),
                )
    if previous != str(root):
        record.write_text(str(root))


def _of_dead_process(tags: Mapping[str, str], host: str) -> bool:
    """Whether a run's process (its host and pid tags) was on ``host`` and is gone."""
    return tags.get(HOST_TAG) == host and not pid_alive(int(tags.get(PID_TAG, "0")))


class Tracker:
    """Runs, params, metrics, tags and artifacts in one MLflow tracking store."""

    def __init__(self, tracking_uri: str, artifact_root: Path | None = None) -> None:
        check_reachable(tracking_uri)
        initialise_store(tracking_uri)
        self.tracking_uri = tracking_uri
        self.artifact_root = artifact_root
        self.client = MlflowClient(tracking_uri)

    def experiment(self, name: str) -> str:
        """Id of the experiment ``name``, created on first use (artifacts under the home when
        the store is local)."""
        found = self.client.get_experiment_by_name(name)
        if found is not None:
            return found.experiment_id
        location = None
        if self.artifact_root is not None:
            folder = urllib.parse.quote(name, safe="")  # one path component: never '../x'
            if folder in ("", ".", ".."):
                raise WorkbenchInputError(f"experiment name {name!r} is not allowed")
            location = (self.artifact_root / folder).as_uri()
        try:
            return self.client.create_experiment(
                name, artifact_location=location, tags={EXPERIMENT_KIND_TAG: EXPERIMENT_KIND}
            )
        except Exception:  # another process created it meanwhile (backend-specific errors)
            found = self.client.get_experiment_by_name(name)
            if found is None:
                raise
            return found.experiment_id

    def start_run(
        self,
        experiment_id: str,
        name: str,
        tags: Mapping[str, Any] | None = None,
        parent_run_id: str | None = None,
    ) -> str:
        all_tags = {
            **source_tags(),
            MLFLOW_RUN_NAME: name,
            HOST_TAG: socket.gethostname(),
            PID_TAG: str(os.getpid()),
            **{k: str(v) for k, v in (tags or {}).items()},
        }
        if parent_run_id:
            all_tags[MLFLOW_PARENT_RUN_ID] = parent_run_id
        run = self.client.create_run(experiment_id, tags=all_tags, run_name=name)
        return run.info.run_id

    def resume_run(self, run_id: str, parent_run_id: str | None = None) -> None:
        """Reopen a run that an interrupted process left behind, under a new parent."""
        tags = {HOST_TAG: socket.gethostname(), PID_TAG: str(os.getpid())}
        if parent_run_id:
            tags[MLFLOW_PARENT_RUN_ID] = parent_run_id
        self.set_tags(run_id, tags)
        self.client.update_run(run_id, status="RUNNING")

    def run_exists(self, run_id: str) -> bool:
        try:
            self.client.get_run(run_id)
        except Exception:  # the store says "not found" with backend-specific exceptions
            return False
        return True

    def run_of_stage(self, run_id: str, identity: str) -> bool:
        """Whether ``run_id`` is a run of this store, not deleted, tagged with the stage
        ``identity``."""
        try:
            run = self.client.get_run(run_id)
        except Exception:  # the store says "not found" with backend-specific exceptions
            return False
        return run.info.lifecycle_stage == "active" and run.data.tags.get(HASH_TAG) == identity

    def delete_runs_of_dead_processes(self, key: str, value: str) -> list[str]:
        """Delete the runs of every experiment tagged ``key = value`` whose process, on this
        host, no longer exists. Returns their ids."""
        host = socket.gethostname()
        experiments = [e.experiment_id for e in self.client.search_experiments()]
        deleted = []
        for chunk in _chunks(experiments, 100):
            runs = self.client.search_runs(
                chunk, filter_string=f"tags.`{key}` = '{value}'", max_results=5000
            )
            for run in runs:
                if _of_dead_process(run.data.tags, host):
                    self.client.delete_run(run.info.run_id)
                    deleted.append(run.info.run_id)
        return deleted

    def run_tag(self, run_id: str, key: str) -> str | None:
        """A tag of a run; None when the run or its tag does not exist."""
        try:
            run = self.client.get_run(run_id)
        except Exception:  # the store says "not found" with backend-specific exceptions
            return None
        return run.data.tags.get(key)

    def set_tags(self, run_id: str, tags: Mapping[str, Any]) -> None:
        items = [RunTag(k, str(v)) for k, v in tags.items()]
        for chunk in _chunks(items, _MAX_PARAMS_PER_BATCH):
            self.client.log_batch(run_id, tags=chunk)

    def log_params(self, run_id: str, params: Mapping[str, Any]) -> None:
        """Flattened params; a resumed run re-logs the same values, which MLflow accepts."""
        existing = self.client.get_run(run_id).data.params
        items = [Param(k, str(v)) for k, v in flatten(params).items() if existing.get(k) != str(v)]
        for chunk in _chunks(items, _MAX_PARAMS_PER_BATCH):
            self.client.log_batch(run_id, params=chunk)

    def log_metrics(self, run_id: str, metrics: Mapping[str, float], step: int) -> None:
        """All of one step's metrics in one request."""
        stamp = _now_ms()
        items = [Metric(k, float(v), stamp, step) for k, v in metrics.items()]
        for chunk in _chunks(items, _MAX_METRICS_PER_BATCH):
            self.client.log_batch(run_id, metrics=chunk)

    def log_dict(self, run_id: str, payload: Mapping[str, Any], artifact_file: str) -> None:
        self.client.log_dict(run_id, dict(payload), artifact_file)

    def read_dict(self, run_id: str, artifact_file: str) -> Any:
        """A JSON artifact of a run (as ``log_dict`` wrote it)."""
        import json
        import tempfile

        with tempfile.TemporaryDirectory() as folder:
            path = self.client.download_artifacts(run_id, artifact_file, folder)
            return json.loads(Path(path).read_text())

    def log_artifact(self, run_id: str, local_path: Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(run_id, str(local_path), artifact_path)

    def log_artifacts(self, run_id: str, local_dir: Path, artifact_path: str | None = None) -> None:
        self.client.log_artifacts(run_id, str(local_dir), artifact_path)

    def finish(self, run_id: str, status: str = "FINISHED", error: str | None = None) -> None:
        """Close a run; a failed one carries its error message as a tag."""
        if error is not None:
            self.set_tags(run_id, {ERROR_TAG: error[:_MAX_ERROR_LENGTH]})
        self.client.set_terminated(run_id, status=status)

    def close_abandoned_runs(self, experiment_id: str) -> list[str]:
        """Mark KILLED the RUNNING runs whose process, on this host, no longer exists (a
        pipeline killed with SIGKILL cannot close its own runs). Returns their ids."""
        host = socket.gethostname()
        closed = []
        runs = self.client.search_runs(
            [experiment_id], filter_string="attributes.status = 'RUNNING'", max_results=5000
        )
        for run in runs:
            if _of_dead_process(run.data.tags, host):
                self.client.set_terminated(run.info.run_id, status="KILLED")
                closed.append(run.info.run_id)
        return closed

    def finished_runs(self, experiment: str, tag: str) -> list[Any]:
        """Finished runs of an experiment that carry ``tag`` (none if it does not exist)."""
        found = self.client.get_experiment_by_name(experiment)
        if found is None:
            return []
        runs = self.client.search_runs(
            [found.experiment_id],
            filter_string="attributes.status = 'FINISHED'",
            max_results=50_000,
        )
        return [run for run in runs if tag in run.data.tags]

    def finished_run_tagged(self, experiment_id: str, key: str, value: str) -> str | None:
        """The latest finished run of the experiment whose tag ``key`` is ``value``."""
        runs = self.client.search_runs(
            [experiment_id],
            filter_string=f"attributes.status = 'FINISHED' and tags.`{key}` = '{value}'",
            order_by=["attributes.start_time DESC"],
            max_results=1,
        )
        return runs[0].info.run_id if runs else None

    def child_runs(self, experiment_id: str, run_id: str) -> list[str]:
        """Ids of the runs nested under ``run_id``."""
        runs = self.client.search_runs(
            [experiment_id], filter_string=f"tags.`{MLFLOW_PARENT_RUN_ID}` = '{run_id}'"
        )
        return [run.info.run_id for run in runs]

    def delete(self, run_id: str) -> None:
        """Move a run to MLflow's deleted runs (``mlflow gc`` removes it for good)."""
        self.client.delete_run(run_id)

    def metric_history(self, run_id: str, key: str) -> list[tuple[int, float]]:
        return [(m.step, m.value) for m in self.client.get_metric_history(run_id, key)]

    def experiment_names(self) -> list[str]:
        """Names of the store's active experiments, sorted."""
        return sorted(e.name for e in self.client.search_experiments())

    def artifact_uri(self, run_id: str) -> str:
        return self.client.get_run(run_id).info.artifact_uri

    def list_artifacts(self, run_id: str, path: str) -> list[str]:
        """Paths (relative to the run's artifact root) of the files directly under ``path``."""
        return [f.path for f in self.client.list_artifacts(run_id, path) if not f.is_dir]

    def download_artifact(self, run_id: str, path: str, destination: Path) -> Path:
        destination.mkdir(parents=True, exist_ok=True)
        return Path(self.client.download_artifacts(run_id, path, str(destination)))

"""Where studies live: a journal file under the home by default (several local processes share
it safely, no server), or an RDB URL (PostgreSQL) that workers on many machines share.

On an RDB storage every running trial sends a heartbeat; a trial whose worker died (SIGKILL,
a lost machine) is failed once its last heartbeat is four intervals old, by whichever
worker starts its next trial first, and retried as a new trial with the same parameters.
Optuna's journal storage has no heartbeats: there a trial records its host and process id, and
a trial killed mid-run is failed and retried when ``workbench study run`` or ``workbench
worker`` next starts on that host. A retried trial's task runs resume from their checkpoints.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

from optuna.exceptions import ExperimentalWarning
from optuna.storages import (
    BaseStorage,
    JournalStorage,
    RDBStorage,
    RetryHeartbeatStaleTrialCallback,
)
from optuna.storages.journal import JournalFileBackend, JournalFileSymlinkLock

from workbench.errors import WorkbenchInputError, first_line
from workbench.home import Home
from workbench.redaction import redacted

JOURNAL_FILE = "studies.journal"
RDB_SCHEMES = ("postgresql", "postgresql+psycopg", "sqlite", "mysql+pymysql")
# Heartbeats and their retry callback are marked experimental by Optuna; they are what makes
# a study survive a lost worker, so the warnings say nothing a user can act on.
warnings.filterwarnings("ignore", category=ExperimentalWarning)

HEARTBEAT_INTERVAL_S = 30
GRACE_FACTOR = 4
MAX_RETRIES = 2


def open_storage(
    home: Home, url: str | None = None, heartbeat: int = HEARTBEAT_INTERVAL_S
) -> BaseStorage:
    """The home's journal file when ``url`` is None, else the RDB storage at ``url``
    (``postgresql://user:password@host/db`` uses psycopg 3), whose trials send a heartbeat
    every ``heartbeat`` seconds and are failed after ``GRACE_FACTOR`` times as long."""
    if url is None:
        home.create()
        journal = home.optuna / JOURNAL_FILE
        check_journal(journal)
        try:
            return JournalStorage(JournalFileBackend(str(journal)))
        except Exception as error:  # records that parse but do not replay (a flipped byte)
            raise WorkbenchInputError(
                f"the study journal '{journal}' is damaged ({type(error).__name__}: "
                f"{first_line(error, 80)} while Optuna replays it): move it aside (its studies "
                "are lost to Optuna, the task runs their trials trained stay cached)"
            ) from None
    scheme = url.partition("://")[0]
    if scheme not in RDB_SCHEMES or "://" not in url:
        raise WorkbenchInputError(
            f"storage '{redacted(url)}' is not a database URL; allowed schemes: "
            f"{', '.join(RDB_SCHEMES)} "
            "(or no --storage for the home's journal file)"
        )
    if scheme == "postgresql":
        url = "postgresql+psycopg" + url[len(scheme) :]
    try:
        return RDBStorage(
            url,
            heartbeat_interval=heartbeat,
            grace_period=GRACE_FACTOR * heartbeat,
            heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(MAX_RETRIES),
            engine_kwargs={"pool_pre_ping": True},
        )
    except Exception as error:
        raise WorkbenchInputError(
            f"cannot open storage '{redacted(url)}': {type(error).__name__}: "
            f"{str(error).splitlines()[0]}"
        ) from None


def check_journal(path: Path) -> None:
    """A journal Optuna can read, or one line naming the damage and the fix, before Optuna
    opens it. Its last record cut short by a kill mid-write (no writer holds the journal's
    lock, so none will finish it) is moved aside into a file of its own, else the next record
    appended would be glued to it and the journal broken for good."""
    if path.exists() and not path.is_file():
        raise WorkbenchInputError(
            f"the study journal '{path}' is not a file (a folder?): move it aside, and a new, "
            "empty one is made; the task runs its trials trained stay cached"
        )
    if not path.is_file():
        return
    lock = JournalFileSymlinkLock(str(path))
    lock.acquire()
    try:
        data = path.read_bytes()
        *lines, tail = data.split(b"\n")
        for number, line in enumerate(lines, start=1):
            if not _journal_record(line):
                raise WorkbenchInputError(
                    f"the study journal '{path}' is damaged at line {number} of {len(lines)} "
                    "(not a JSON record): move it aside (its studies are lost to Optuna, the "
                    "task runs their trials trained stay cached) or mend that line"
                )
        if tail and not tail.startswith(b"{"):
            raise WorkbenchInputError(
                f"the study journal '{path}' ends in {len(tail):,} bytes that are no record "
                "(not an Optuna journal?): move it aside, and a new, empty one is made"
            )
        if tail:
            aside = path.with_name(f"{path.name}.cut-{time.strftime('%Y%m%d-%H%M%S')}")
            aside.write_bytes(tail)
            with open(path, "r+b") as handle:
                handle.truncate(len(data) - len(tail))
    finally:
        lock.release()


def _journal_record(line: bytes) -> bool:
    """Whether ``line`` is an Optuna journal record: a JSON object with an operation code."""
    try:
        record = json.loads(line)
    except (ValueError, RecursionError):  # not JSON, not UTF-8, nested past the limit
        return False
    return isinstance(record, dict) and type(record.get("op_code")) is int


def describe(storage: BaseStorage) -> str:
    """The storage, for messages (no password)."""
    if isinstance(storage, RDBStorage):
        return redacted(str(storage.engine.url))
    return "journal file"

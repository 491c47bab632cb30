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

import warnings

from optuna.exceptions import ExperimentalWarning
from optuna.storages import (
    BaseStorage,
    JournalStorage,
    RDBStorage,
    RetryHeartbeatStaleTrialCallback,
)
from optuna.storages.journal import JournalFileBackend

from workbench.errors import WorkbenchInputError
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
        return JournalStorage(JournalFileBackend(str(home.optuna / JOURNAL_FILE)))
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


def describe(storage: BaseStorage) -> str:
    """The storage, for messages (no password)."""
    if isinstance(storage, RDBStorage):
        return redacted(str(storage.engine.url))
    return "journal file"

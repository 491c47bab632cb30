"""Atomic files and the on-disk stage cache.

A stage writes into ``stages/<identity>.partial/output``; only when it returns is that folder
renamed to ``stages/<identity>``, so a folder named by a bare identity is always a finished,
complete result. A kill at any moment leaves at worst a ``.partial`` folder, which the next run
resumes from its checkpoint.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import socket
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.files import atomic_path

LockWait = Callable[[str, float], None]
LOCK_WAIT_REPORT_S = 10.0
LOCK_POLL_S = 0.2


def write_json(path: Path, payload: Any) -> None:
    with atomic_path(path) as temporary:
        temporary.write_text(json.dumps(payload, indent=2, sort_keys=True, default=str))


def read_json(path: Path) -> Any:
    return json.loads(path.read_text())


MANIFEST = "manifest.json"


@dataclass(frozen=True)
class StageFolder:
    """The cache folders of one stage identity."""

    stages_root: Path
    identity: str

    @property
    def final(self) -> Path:
        return self.stages_root / self.identity

    @property
    def partial(self) -> Path:
        return self.stages_root / f"{self.identity}.partial"

    @property
    def output(self) -> Path:
        return self.partial / "output"

    @property
    def checkpoints(self) -> Path:
        return self.partial / "checkpoint"

    @property
    def run_id_file(self) -> Path:
        return self.partial / "run_id"

    def is_finished(self) -> bool:
        """The final folder holds a manifest that reads back as this stage's."""
        try:
            manifest = read_json(self.final / MANIFEST)
        except (OSError, ValueError):  # missing, a folder, truncated, not UTF-8, not JSON
            return False
        return isinstance(manifest, dict) and manifest.get("identity") == self.identity

    def set_aside_damaged(self) -> Path | None:
        """A final folder that is not a finished stage's (its manifest missing or unreadable:
        a disk that filled, a hand that edited) renamed aside, so that the stage runs again;
        where it went, or None when there was none."""
        if not self.final.exists() or self.is_finished():
            return None
        stamp = f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"
        aside = self.stages_root / f"{self.identity}.damaged-{stamp}"
        os.replace(self.final, aside)
        return aside

    def manifest(self) -> dict[str, Any]:
        return read_json(self.final / MANIFEST)

    def prepare(self) -> None:
        self.output.mkdir(parents=True, exist_ok=True)
        self.checkpoints.mkdir(parents=True, exist_ok=True)

    def remove_leftover(self) -> None:
        """Of a finished stage, the ``.partial`` folder a kill between ``publish``'s rename
        and its clean-up left behind (its checkpoints and run id): nothing resumes from it."""
        shutil.rmtree(self.partial, ignore_errors=True)

    def publish(self, manifest: dict[str, Any]) -> None:
        """Make the output the finished result: manifest last, then one rename."""
        write_json(self.output / MANIFEST, manifest)
        os.replace(self.output, self.final)
        shutil.rmtree(self.partial, ignore_errors=True)

    @contextlib.contextmanager
    def lock(self, waiting: LockWait | None = None) -> Iterator[None]:
        """Exclusive while held: two pipelines sharing a home never run the same stage at once.
        While another process holds it, ``waiting(holder, seconds)`` hears every
        ``LOCK_WAIT_REPORT_S`` who (the holder's pid and host, as it wrote them)."""
        locks = self.stages_root / ".locks"
        locks.mkdir(parents=True, exist_ok=True)
        with open(locks / self.identity, "a+") as handle:
            started, told = time.monotonic(), -LOCK_WAIT_REPORT_S
            while True:
                try:
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    waited = time.monotonic() - started
                    if waiting is not None and waited - told >= LOCK_WAIT_REPORT_S:
                        handle.seek(0)
                        waiting(handle.read().strip() or "another process", waited)
                        told = waited
                    time.sleep(LOCK_POLL_S)
            handle.seek(0)
            handle.truncate()
            handle.write(f"pid {os.getpid()} on {socket.gethostname()}")
            handle.flush()
            try:
                yield
            finally:
                handle.truncate(0)
                fcntl.flock(handle, fcntl.LOCK_UN)

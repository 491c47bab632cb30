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

from workbench.files import atomic_path, file_listing, listing_mismatch

LockWait = Callable[[str, float], None]
LOCK_WAIT_REPORT_S = 10.0
LOCK_POLL_S = 0.2


def write_json(path: Path, payload: Any) -> None:
    with atomic_path(path) as temporary:
        temporary.write_text(json.dumps(payload, indent=2, sort_keys=True, default=str))


def read_json(path: Path) -> Any:
    return json.loads(path.read_text())


MANIFEST = "manifest.json"
OUTPUT_FILES = "files"
"""The manifest's listing of the stage's output files (relative path -> bytes, SHA-256)."""


def relist_outputs(folder: Path) -> None:
    """The manifest of a copied stage folder whose files were re-encoded or left out (a
    bundle's smaller export) made to list the copy's files; one without a listing is left."""
    manifest = read_json(folder / MANIFEST)
    if OUTPUT_FILES in manifest:
        manifest[OUTPUT_FILES] = file_listing(folder, leave_out={MANIFEST})
        write_json(folder / MANIFEST, manifest)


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
        """The final folder holds a manifest that reads back as this stage's, and every file
        it lists is there as it was written."""
        return self.damage() is None

    def damage(self) -> str | None:
        """Why the final folder is not this stage's finished result, or None when it is."""
        try:
            manifest = read_json(self.final / MANIFEST)
        except (OSError, ValueError):  # missing, a folder, truncated, not UTF-8, not JSON
            return "no readable manifest"
        if not isinstance(manifest, dict) or manifest.get("identity") != self.identity:
            return "a manifest of another stage"
        if OUTPUT_FILES not in manifest:  # finished before outputs were listed: not checked
            return None
        return listing_mismatch(self.final, manifest[OUTPUT_FILES])

    def set_aside_damaged(self) -> tuple[Path, str] | None:
        """A final folder that is not a finished stage's (its manifest missing or unreadable, a
        file it lists missing or changed: a disk that filled, a hand that edited) renamed
        aside, so that the stage runs again; where it went and why, or None when there was
        none."""
        reason = self.damage() if self.final.exists() else None
        if reason is None:
            return None
        stamp = f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"
        aside = self.stages_root / f"{self.identity}.damaged-{stamp}"
        os.replace(self.final, aside)
        return aside, reason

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
        """Make the output the finished result: manifest last (listing every output file with
        its checksum), then one rename."""
        listing = file_listing(self.output, leave_out={MANIFEST})
        write_json(self.output / MANIFEST, {**manifest, OUTPUT_FILES: listing})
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

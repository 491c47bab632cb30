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
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.files import atomic_path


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
        return (self.final / MANIFEST).is_file()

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
    def lock(self) -> Iterator[None]:
        """Exclusive while held: two pipelines sharing a home never run the same stage at once."""
        locks = self.stages_root / ".locks"
        locks.mkdir(parents=True, exist_ok=True)
        with open(locks / self.identity, "w") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

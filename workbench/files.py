"""Files written atomically: a reader never sees half a file. Below every layer (the learner,
the skill models and the pipeline all write through it)."""

from __future__ import annotations

import contextlib
import hashlib
import os
import uuid
from collections.abc import Collection, Iterator
from pathlib import Path

TEMPORARY_PREFIX = ".tmp-"


@contextlib.contextmanager
def atomic_path(final: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``final`` (same suffix, so writers that append one are
    content); it replaces ``final`` only if the block finishes without error."""
    final.parent.mkdir(parents=True, exist_ok=True)
    temporary = final.with_name(f"{TEMPORARY_PREFIX}{uuid.uuid4().hex[:8]}-{final.name}")
    try:
        yield temporary
        os.replace(temporary, final)
    finally:
        temporary.unlink(missing_ok=True)


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_listing(folder: Path, leave_out: Collection[str] = ()) -> dict[str, dict[str, object]]:
    """Every file under ``folder`` but those named in ``leave_out`` (relative POSIX paths),
    with its size and SHA-256: what a later reader checks the folder against."""
    return {
        path.relative_to(folder).as_posix(): {"sha256": sha256(path), "bytes": path.stat().st_size}
        for path in sorted(folder.rglob("*"))
        if path.is_file() and path.relative_to(folder).as_posix() not in leave_out
    }


def listing_mismatch(folder: Path, listing: object) -> str | None:
    """The first way ``folder`` differs from ``listing`` (a file listed there missing, of
    another size or checksum, or the listing malformed), or None when every listed file is
    as listed; files not listed are not looked at."""
    if not isinstance(listing, dict):
        return "its file listing is malformed"
    for relative, listed in listing.items():
        path = folder / relative
        if not isinstance(listed, dict) or ".." in Path(relative).parts:
            return "its file listing is malformed"
        if not path.is_file():
            return f"'{relative}' is missing"
        if path.stat().st_size != listed.get("bytes") or sha256(path) != listed.get("sha256"):
            return f"'{relative}' does not match its checksum"
    return None


def remove_unfinished_writes(folder: Path) -> None:
    """Delete the temporary files under ``folder`` that writes killed before their rename left
    behind (a SIGKILL inside ``atomic_path`` skips its clean-up): a half-written file must not
    become part of a finished result."""
    for leftover in folder.rglob(f"{TEMPORARY_PREFIX}*"):
        if leftover.is_file():
            leftover.unlink()


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

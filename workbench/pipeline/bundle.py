"""Stage bundles: finished stages packed into one file, and unpacked into another home's cache.

A bundle is a gzipped tar holding ``bundle.json`` and ``stages/<identity>/...``, the folders of
finished stages as the cache keeps them. ``bundle.json`` lists, per stage, its identity and the
SHA-256 and size of every file. Importing checks everything before it moves anything into the
cache: the member names (regular files under the listed stage folders, nothing else), the
checksums, and each stage's identity, recomputed from its manifest (kind, schema, the
config's identity values, input identities) exactly as the pipeline computes it. A bundle
that fails any check is refused whole; a stage already finished in the home is kept as it is.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import tarfile
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from pydantic import BaseModel

from workbench.config import validate
from workbench.errors import WorkbenchInputError
from workbench.files import atomic_path, file_listing, listing_mismatch, pid_alive
from workbench.pipeline.artifacts import MANIFEST, StageFolder, relist_outputs
from workbench.pipeline.identity import identity_values, stage_identity

BUNDLE_FORMAT = 1
INDEX = "bundle.json"
IMPORT_RECORD = "imported.json"
IMPORT_PREFIX = ".import-"
MAX_INDEX_BYTES = 1 << 20

FileTransform = Callable[[Path, Path], bool]
"""``(source file, target file) -> handled``: writes ``target`` itself (a smaller encoding of
the file) or leaves it unwritten (the file left out) and returns True, or returns False to
have the file copied as it is."""


@dataclass(frozen=True)
class ImportedStage:
    name: str
    identity: str
    status: str  # imported | already present


def stage_folder_copy(source: Path, target: Path, transform: FileTransform | None = None) -> None:
    """Copy one finished stage folder, passing each file through ``transform`` (the copy's
    manifest then lists the files as written)."""
    for path in sorted(source.rglob("*")):
        if not path.is_file():
            continue
        destination = target / path.relative_to(source)
        destination.parent.mkdir(parents=True, exist_ok=True)
        if transform is None or not transform(path, destination):
            shutil.copy2(path, destination)
    if transform is not None:
        relist_outputs(target)


def write_bundle(staged: Path, stages: Mapping[str, str], path: Path, about: Mapping[str, Any]):
    """Pack the stage folders under ``staged/<identity>`` (stage name -> identity) into the
    bundle ``path``, atomically; ``about`` goes into ``bundle.json`` as it is."""
    index: dict[str, Any] = {
        "format": BUNDLE_FORMAT,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **about,
        "stages": {},
    }
    for name, identity in stages.items():
        folder = staged / identity
        index["stages"][name] = {
            "identity": identity,
            "files": file_listing(folder),
        }
    payload = json.dumps(index, indent=2, sort_keys=True).encode()
    with atomic_path(path) as temporary, tarfile.open(temporary, "w:gz") as tar:
        info = tarfile.TarInfo(INDEX)
        info.size, info.mtime = len(payload), int(time.time())
        tar.addfile(info, io.BytesIO(payload))
        for name, identity in stages.items():
            for relative in index["stages"][name]["files"]:
                tar.add(staged / identity / relative, f"stages/{identity}/{relative}")


def read_index(path: Path) -> dict[str, Any]:
    """The bundle's ``bundle.json``, checked for shape; a one-line error otherwise."""
    if not path.is_file():
        raise WorkbenchInputError(f"bundle '{path}' is not a file")
    try:
        with tarfile.open(path, "r:gz") as tar:
            member = tar.next()
            if member is None or member.name != INDEX or not member.isfile():
                raise WorkbenchInputError(f"bundle '{path}' does not start with {INDEX}")
            if member.size > MAX_INDEX_BYTES:
                raise WorkbenchInputError(f"bundle '{path}': {INDEX} is over 1 MiB")
            handle = tar.extractfile(member)
            index = json.loads(handle.read()) if handle else None
    except (
        tarfile.TarError,
        OSError,
        EOFError,
        json.JSONDecodeError,
        UnicodeDecodeError,
        RecursionError,
    ) as e:
        raise WorkbenchInputError(
            f"bundle '{path}' cannot be read ({type(e).__name__}); expected a .tar.gz "
            "written by 'workbench skills export' or 'workbench runs export'"
        ) from None
    if not isinstance(index, dict) or index.get("format") != BUNDLE_FORMAT:
        raise WorkbenchInputError(
            f"bundle '{path}' has format {index.get('format') if isinstance(index, dict) else '?'}"
            f"; this workbench reads format {BUNDLE_FORMAT}"
        )
    stages = index.get("stages")
    if not isinstance(stages, dict) or not stages:
        raise WorkbenchInputError(f"bundle '{path}' lists no stages")
    for name, entry in stages.items():
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("identity"), str)
            and len(entry["identity"]) == 16
            and all(c in "0123456789abcdef" for c in entry["identity"])
            and isinstance(entry.get("files"), dict)
            and MANIFEST in entry["files"]
        ):
            raise WorkbenchInputError(f"bundle '{path}': stage '{name}' is listed malformed")
        for relative, listed in entry["files"].items():
            problem = _listed_file_problem(relative, listed)
            if problem:
                raise WorkbenchInputError(
                    f"bundle '{path}': stage '{name}' lists file {relative!r}, {problem}"
                )
    return index


SHA256 = re.compile(r"[0-9a-f]{64}")


def _listed_file_problem(relative: str, listed: Any) -> str | None:
    """What is wrong with one entry of a stage's file list (None when nothing is)."""
    parts = PurePosixPath(relative).parts
    if not relative or relative.startswith("/") or any(p in ("", ".", "..") for p in parts):
        return "which is no relative path inside the stage's folder"
    if not (
        isinstance(listed, dict)
        and isinstance(listed.get("bytes"), int)
        and not isinstance(listed["bytes"], bool)
        and listed["bytes"] >= 0
        and isinstance(listed.get("sha256"), str)
        and SHA256.fullmatch(listed["sha256"])
    ):
        return "without a size in bytes and a SHA-256"
    return None


def import_bundle(
    path: Path, stages_root: Path, configs: Mapping[str, type[BaseModel]]
) -> list[ImportedStage]:
    """Unpack the bundle into the stage cache ``stages_root``, all of it or nothing; its
    stages may be of the kinds of ``configs`` (kind -> config model), each stage's config
    valid for its kind."""
    index = read_index(path)
    expected = {
        f"stages/{entry['identity']}/{relative}": (name, entry["files"][relative])
        for name, entry in index["stages"].items()
        for relative in entry["files"]
    }
    stages_root.mkdir(parents=True, exist_ok=True)
    remove_abandoned_imports(stages_root)
    prefix = f"{IMPORT_PREFIX}{os.getpid()}-"
    with tempfile.TemporaryDirectory(dir=stages_root, prefix=prefix) as scratch:
        unpacked = Path(scratch)
        _extract_listed(path, expected, unpacked)
        for name, entry in index["stages"].items():
            _check_stage(path, name, entry, unpacked / "stages" / entry["identity"], configs)
        results = []
        for name, entry in index["stages"].items():
            identity = entry["identity"]
            folder = StageFolder(stages_root, identity)
            with folder.lock():
                if folder.is_finished():
                    results.append(ImportedStage(name, identity, "already present"))
                    continue
                source = unpacked / "stages" / identity
                about = {k: v for k, v in index.items() if k not in ("stages", "format")}
                record = {"bundle": path.name, **about}
                (source / IMPORT_RECORD).write_text(json.dumps(record, indent=2, sort_keys=True))
                folder.set_aside_damaged()
                os.replace(source, folder.final)
                results.append(ImportedStage(name, identity, "imported"))
    return results


def remove_abandoned_imports(stages_root: Path) -> None:
    """The scratch folders of imports whose process is gone (a SIGKILL skips clean-up)."""
    for folder in stages_root.glob(f"{IMPORT_PREFIX}*"):
        pid = folder.name.removeprefix(IMPORT_PREFIX).partition("-")[0]
        if not (pid.isdigit() and pid_alive(int(pid))):
            shutil.rmtree(folder, ignore_errors=True)


def _extract_listed(path: Path, expected: Mapping[str, Any], target: Path) -> None:
    """Extract exactly the listed regular files; any other member refuses the bundle."""
    seen = set()
    with tarfile.open(path, "r:gz") as tar:
        for member in tar:
            if member.name == INDEX:
                continue
            if member.name not in expected or not member.isfile() or member.name in seen:
                raise WorkbenchInputError(
                    f"bundle '{path}' holds '{member.name}', which its {INDEX} does not list "
                    "as a file"
                )
            parts = PurePosixPath(member.name).parts
            if any(part in ("", ".", "..") for part in parts):
                raise WorkbenchInputError(f"bundle '{path}' holds an unsafe path '{member.name}'")
            listed = expected[member.name][1]["bytes"]
            if member.size != listed:  # before a byte is written: no 200 MiB behind "bytes: 1"
                raise WorkbenchInputError(
                    f"bundle '{path}': '{member.name}' holds {member.size:,} bytes, its "
                    f"{INDEX} lists {listed:,}"
                )
            seen.add(member.name)
            destination = target.joinpath(*parts)
            destination.parent.mkdir(parents=True, exist_ok=True)
            source = tar.extractfile(member)
            assert source is not None
            with open(destination, "wb") as handle:
                shutil.copyfileobj(source, handle)
    missing = sorted(set(expected) - seen)
    if missing:
        raise WorkbenchInputError(f"bundle '{path}' lacks '{missing[0]}', which it lists")


def _check_stage(
    path: Path,
    name: str,
    entry: Mapping[str, Any],
    folder: Path,
    configs: Mapping[str, type[BaseModel]],
) -> None:
    mismatch = listing_mismatch(folder, entry["files"])
    if mismatch is not None:
        raise WorkbenchInputError(f"bundle '{path}': of '{name}', {mismatch}")
    try:
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        if "kind" not in manifest and "function" in manifest:
            raise WorkbenchInputError(
                f"bundle '{path}': stage '{name}' was written before identities by stage kind "
                "and schema; its identity would match no stage of this version, so run the "
                "stage again"
            )
        kind = manifest["kind"]
        if kind not in configs:
            raise WorkbenchInputError(
                f"bundle '{path}': stage '{name}' is of kind '{kind}'; this bundle may hold "
                f"{', '.join(configs)}"
            )
        try:
            config = validate(configs[kind], manifest["config"])
        except WorkbenchInputError as error:
            raise WorkbenchInputError(
                f"bundle '{path}': the config of stage '{name}' is not valid: {error}"
            ) from None
        identity = stage_identity(
            kind,
            manifest["schema"],
            identity_values(config),
            {need: Path(p).name for need, p in manifest["inputs"].items()},
        )
    except (
        KeyError,
        TypeError,
        AttributeError,
        json.JSONDecodeError,
        UnicodeDecodeError,
        RecursionError,
    ) as error:
        raise WorkbenchInputError(
            f"bundle '{path}': the manifest of '{name}' is malformed ({type(error).__name__})"
        ) from None
    # the identity recomputed from the config, and the one the manifest states, are the listed
    if manifest.get("stage") != name or {identity, manifest.get("identity")} != {entry["identity"]}:
        raise WorkbenchInputError(
            f"bundle '{path}': stage '{name}' is listed as {entry['identity']}, but its "
            f"manifest is of '{manifest.get('stage')}' with identity {identity}"
        )

"""Stage bundles: finished stages packed into one file, and unpacked into another home's cache.

A bundle is a gzipped tar holding ``bundle.json`` and ``stages/<identity>/...``, the folders of
finished stages as the cache keeps them. ``bundle.json`` lists, per stage, its identity and the
SHA-256 and size of every file. Importing checks everything before it moves anything into the
cache: the index and every manifest against their schemas (``bundle_schema``), what the bundle
unpacks to against a cap, the member names (regular files under the listed stage folders,
nothing else), the checksums (the bundle's and the manifest's own), and each stage's identity,
recomputed from its manifest (kind, schema, the config's identity values, input identities)
exactly as the pipeline computes it. A bundle that fails any check is refused whole; a stage
already finished in the home is kept as it is. Each imported stage keeps an import record of
where it came from (``provenance``).
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import socket
import tarfile
import tempfile
import time
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from pydantic import BaseModel

from workbench import __version__
from workbench.config import validate
from workbench.errors import MAX_UNPACKED_MIB, WorkbenchInputError, first_line, shown
from workbench.files import atomic_path, file_listing, listing_mismatch, pid_alive, sha256
from workbench.pipeline.artifacts import MANIFEST, StageFolder, relist_outputs, write_json
from workbench.pipeline.bundle_schema import (
    BundleIndex,
    ListedFile,
    StageEntry,
    StageManifest,
    checked,
)
from workbench.pipeline.identity import identity_values, stage_identity

BUNDLE_FORMAT = 1
INDEX = "bundle.json"
IMPORT_RECORD = "imported.json"
IMPORT_PREFIX = ".import-"
BUNDLE_SUFFIX = ".tar.gz"
MAX_INDEX_BYTES = 1 << 20
MAX_UNPACKED_BYTES = MAX_UNPACKED_MIB << 20

FileTransform = Callable[[Path, Path], bool]
"""``(source file, target file) -> handled``: writes ``target`` itself (a smaller encoding of
the file) or leaves it unwritten (the file left out) and returns True, or returns False to
have the file copied as it is."""


@dataclass(frozen=True)
class ImportedStage:
    name: str
    identity: str
    status: str  # imported | already present | run restored
    run_id: str | None = None
    """The MLflow run the import made for it, where it made one."""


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


def check_bundle_path(path: Path) -> None:
    """Where an export may write its bundle: a ``.tar.gz`` name in a folder that exists and
    can be written, not an existing folder."""
    if not path.name.endswith(BUNDLE_SUFFIX):
        raise WorkbenchInputError(f"bundle path '{path}' must end in {BUNDLE_SUFFIX}")
    if not path.parent.is_dir():
        raise WorkbenchInputError(f"bundle path '{path}': folder '{path.parent}' does not exist")
    if path.exists() and not path.is_file():
        raise WorkbenchInputError(f"bundle path '{path}' is a folder; give a file's name")
    if not os.access(path.parent, os.W_OK):
        raise WorkbenchInputError(
            f"bundle path '{path}': folder '{path.parent}' cannot be written; choose another"
        )


def write_bundle(staged: Path, stages: Mapping[str, str], path: Path, about: Mapping[str, Any]):
    """Pack the stage folders under ``staged/<identity>`` (stage name -> identity) into the
    bundle ``path``, atomically; ``about`` goes into ``bundle.json`` as it is."""
    index: dict[str, Any] = {
        "format": BUNDLE_FORMAT,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "host": socket.gethostname(),
        "workbench_version": __version__,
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
    try:
        with atomic_path(path) as temporary, tarfile.open(temporary, "w:gz") as tar:
            info = tarfile.TarInfo(INDEX)
            info.size, info.mtime = len(payload), int(time.time())
            tar.addfile(info, io.BytesIO(payload))
            for name, identity in stages.items():
                for relative in index["stages"][name]["files"]:
                    tar.add(staged / identity / relative, f"stages/{identity}/{relative}")
    except OSError as error:  # the bundle's folder, not a temporary file, is what to name
        if error.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise WorkbenchInputError(
                f"bundle path '{path}': its folder cannot be written ({error.strerror}); "
                "choose another"
            ) from None
        raise OSError(error.errno, error.strerror, str(path)) from None


def read_index(path: Path) -> BundleIndex:
    """The bundle's ``bundle.json``, checked against its schema; a one-line error otherwise."""
    if not path.is_file():
        raise WorkbenchInputError(f"bundle '{path}' is not a file")
    with reading_bundle(path), tarfile.open(path, "r:gz") as tar:
        member = tar.next()
        if member is None or member.name != INDEX or not member.isfile():
            raise WorkbenchInputError(f"bundle '{path}' does not start with {INDEX}")
        if member.size > MAX_INDEX_BYTES:
            raise WorkbenchInputError(f"bundle '{path}': {INDEX} is over 1 MiB")
        handle = tar.extractfile(member)
        index = json.loads(handle.read()) if handle else None
    if not isinstance(index, dict) or index.get("format") != BUNDLE_FORMAT:
        found = index.get("format") if isinstance(index, dict) else None
        raise WorkbenchInputError(
            f"bundle '{path}' has format {shown(found)}; this workbench reads only format "
            f"{BUNDLE_FORMAT}"
        )
    parsed: BundleIndex = checked(BundleIndex, index, f"bundle '{path}': its {INDEX}")
    for name, entry in parsed.stages.items():
        if MANIFEST not in entry.files:
            raise WorkbenchInputError(f"bundle '{path}': stage '{name}' lists no {MANIFEST}")
    return parsed


@contextlib.contextmanager
def reading_bundle(path: Path) -> Iterator[None]:
    """A bundle that cannot be read (cut short, not gzip, damaged members, JSON nested past
    the recursion limit) is one line naming it; a file-system error that is the machine's
    state (a full disk) keeps its own."""
    try:
        yield
    except (
        tarfile.TarError,
        EOFError,
        zlib.error,
        json.JSONDecodeError,
        UnicodeDecodeError,
        RecursionError,
    ) as error:
        raise WorkbenchInputError(
            f"bundle '{path}' cannot be read ({type(error).__name__}: {first_line(error, 80)})"
            "; expected a whole .tar.gz written by 'workbench skills export' or "
            "'workbench runs export'"
        ) from None
    except OSError as error:
        if error.errno is not None:  # the disk's or the folder's, not the file's content
            raise
        raise WorkbenchInputError(
            f"bundle '{path}' cannot be read ({type(error).__name__}: {first_line(error, 80)})"
            "; expected a whole .tar.gz"
        ) from None


@dataclass(frozen=True)
class UnpackedStage:
    """One stage of a bundle, unpacked into the import's scratch folder and checked."""

    name: str
    identity: str
    folder: Path
    manifest: StageManifest
    config: BaseModel


@dataclass(frozen=True)
class UnpackedBundle:
    path: Path
    index: BundleIndex
    sha256: str
    stages: list[UnpackedStage]
    signed_by: str | None = None
    """The trusted principal whose SSH key signed the bundle, where it was checked."""


@contextlib.contextmanager
def unpacked_bundle(
    path: Path,
    stages_root: Path,
    configs: Mapping[str, type[BaseModel]],
    max_bytes: int = MAX_UNPACKED_BYTES,
    signed_by: str | None = None,
) -> Iterator[UnpackedBundle]:
    """The bundle unpacked into a scratch folder of the home (``stages_root``) and checked
    whole: the index, the extraction cap, every member, every manifest, each stage's identity
    recomputed from its config. Its stages may be of the kinds of ``configs`` (kind -> config
    model). Nothing outside the scratch folder is written; it is removed on leaving."""
    index = read_index(path)
    listed = index.listed_bytes()
    if listed > max_bytes:
        raise WorkbenchInputError(
            f"bundle '{path}' unpacks to {listed / 2**20:,.1f} MiB, over the limit of "
            f"{max_bytes / 2**20:,.0f} MiB; pass --max-unpacked-mib to raise it"
        )
    expected = {
        f"stages/{entry.identity}/{relative}": listed_file
        for entry in index.stages.values()
        for relative, listed_file in entry.files.items()
    }
    stages_root.mkdir(parents=True, exist_ok=True)
    remove_abandoned_imports(stages_root)
    prefix = f"{IMPORT_PREFIX}{os.getpid()}-"
    with tempfile.TemporaryDirectory(dir=stages_root, prefix=prefix) as scratch:
        unpacked = Path(scratch)
        _extract_listed(path, expected, unpacked, max_bytes)
        stages = [
            _check_stage(path, name, entry, unpacked / "stages" / entry.identity, configs)
            for name, entry in index.stages.items()
        ]
        yield UnpackedBundle(path, index, sha256(path), stages, signed_by)


def publish_stages(
    bundle: UnpackedBundle,
    stages_root: Path,
    records: Mapping[str, Mapping[str, Any]] | None = None,
    locked: bool = False,
) -> list[ImportedStage]:
    """Move the bundle's checked stages into the cache, each with its import record (where it
    came from, and ``records[name]``: what the importer made of it, such as its MLflow run);
    a stage the home has finished already is kept as it is. Each stage's lock is taken,
    unless the caller holds them (``locked``: a pipeline's driver importing what it ran)."""
    results = []
    for stage in bundle.stages:
        folder = StageFolder(stages_root, stage.identity)
        with contextlib.nullcontext() if locked else folder.lock():
            if folder.is_finished():
                results.append(ImportedStage(stage.name, stage.identity, "already present"))
                continue
            record = {**provenance(bundle), **(records or {}).get(stage.name, {})}
            write_json(stage.folder / IMPORT_RECORD, record)
            folder.set_aside_damaged()
            os.replace(stage.folder, folder.final)
            results.append(ImportedStage(stage.name, stage.identity, "imported"))
    return results


def provenance(bundle: UnpackedBundle) -> dict[str, Any]:
    """Where an imported stage came from: the bundle's file and content, the host and the
    workbench version that exported it (the stage's own host for bundles older than that
    record), and when and by whom it was imported."""
    first = bundle.stages[0].manifest if bundle.stages else None
    return {
        "bundle": bundle.path.name,
        "bundle_sha256": bundle.sha256,
        "created": bundle.index.created,
        "exported_by": bundle.index.host or (first.host if first else ""),
        "exported_version": bundle.index.workbench_version or "unknown",
        "imported": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "imported_by": socket.gethostname(),
        "importer_version": __version__,
        **({"signed_by": bundle.signed_by} if bundle.signed_by else {}),
    }


def import_bundle(
    path: Path,
    stages_root: Path,
    configs: Mapping[str, type[BaseModel]],
    max_bytes: int = MAX_UNPACKED_BYTES,
) -> list[ImportedStage]:
    """Unpack the bundle into the stage cache ``stages_root``, all of it or nothing."""
    with unpacked_bundle(path, stages_root, configs, max_bytes) as bundle:
        return publish_stages(bundle, stages_root)


def remove_abandoned_imports(stages_root: Path) -> None:
    """The scratch folders of imports whose process is gone (a SIGKILL skips clean-up)."""
    for folder in stages_root.glob(f"{IMPORT_PREFIX}*"):
        pid = folder.name.removeprefix(IMPORT_PREFIX).partition("-")[0]
        if not (pid.isdigit() and pid_alive(int(pid))):
            shutil.rmtree(folder, ignore_errors=True)


def _extract_listed(
    path: Path, expected: Mapping[str, ListedFile], target: Path, max_bytes: int
) -> None:
    """Extract exactly the listed regular files, at most ``max_bytes`` of them counted as
    they stream; any other member refuses the bundle."""
    seen = set()
    written = 0
    with reading_bundle(path), tarfile.open(path, "r:gz") as tar:
        for member in tar:
            if member.name == INDEX:
                continue
            if member.name not in expected or not member.isfile() or member.name in seen:
                raise WorkbenchInputError(
                    f"bundle '{path}' holds {shown(member.name)}, which its {INDEX} does not "
                    "list as a file"
                )
            listed = expected[member.name].bytes
            if member.size != listed:  # before a byte is written: no 200 MiB behind "bytes: 1"
                raise WorkbenchInputError(
                    f"bundle '{path}': '{member.name}' holds {member.size:,} bytes, its "
                    f"{INDEX} lists {listed:,}"
                )
            seen.add(member.name)
            destination = target.joinpath(*PurePosixPath(member.name).parts)
            destination.parent.mkdir(parents=True, exist_ok=True)
            source = tar.extractfile(member)
            assert source is not None
            with open(destination, "wb") as handle:
                while block := source.read(1 << 20):
                    written += len(block)
                    if written > max_bytes:
                        raise WorkbenchInputError(
                            f"bundle '{path}' streams over {max_bytes / 2**20:,.0f} MiB; pass "
                            "--max-unpacked-mib to raise the limit"
                        )
                    handle.write(block)
    missing = sorted(set(expected) - seen)
    if missing:
        raise WorkbenchInputError(f"bundle '{path}' lacks '{missing[0]}', which it lists")


def _check_stage(
    path: Path,
    name: str,
    entry: StageEntry,
    folder: Path,
    configs: Mapping[str, type[BaseModel]],
) -> UnpackedStage:
    listed = {relative: listed.model_dump() for relative, listed in entry.files.items()}
    mismatch = listing_mismatch(folder, listed)
    if mismatch is not None:
        raise WorkbenchInputError(f"bundle '{path}': of '{name}', {mismatch}")
    what = f"bundle '{path}': the manifest of '{name}'"
    with reading_bundle(path):
        document = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    if isinstance(document, dict) and "kind" not in document and "function" in document:
        raise WorkbenchInputError(
            f"bundle '{path}': stage '{name}' was written before identities by stage kind "
            "and schema; its identity would match no stage of this version, so run the "
            "stage again"
        )
    manifest: StageManifest = checked(StageManifest, document, what)
    if manifest.kind not in configs:
        raise WorkbenchInputError(
            f"bundle '{path}': stage '{name}' is of kind {shown(manifest.kind)}; this bundle "
            f"may hold {', '.join(configs)}"
        )
    try:
        config = validate(configs[manifest.kind], manifest.config)
    except WorkbenchInputError as error:
        raise WorkbenchInputError(
            f"bundle '{path}': the config of stage '{name}' is not valid: {error}"
        ) from None
    identity = stage_identity(
        manifest.kind,
        manifest.schema_,
        identity_values(config),
        {need: PurePosixPath(p).name for need, p in manifest.inputs.items()},
    )
    # the identity recomputed from the config, and the one the manifest states, are the listed
    if manifest.stage != name or {identity, manifest.identity} != {entry.identity}:
        raise WorkbenchInputError(
            f"bundle '{path}': stage '{name}' is listed as {entry.identity}, but its "
            f"manifest is of {shown(manifest.stage)} with identity {identity}"
        )
    # the manifest's own hashes of the stage's files (its policy among them) hold too
    if manifest.files is not None:
        own = {relative: listed.model_dump() for relative, listed in manifest.files.items()}
        mismatch = listing_mismatch(folder, own)
        if mismatch is not None:
            raise WorkbenchInputError(
                f"bundle '{path}': of '{name}', {mismatch} in its manifest's own listing"
            )
    return UnpackedStage(name, entry.identity, folder, manifest, config)

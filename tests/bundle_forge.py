"""Crafted bundles for the trust tests: a real export with members rewritten and, unless told
otherwise, its ``bundle.json`` made to list the rewritten members as they now are, so that a
forgery passes the outer checks (names, sizes, checksums) and reaches the deeper ones."""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import random
import tarfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from workbench.pipeline.bundle import INDEX

PAPER_BUNDLES = Path(__file__).resolve().parents[1] / "docs" / "results" / "paper" / "bundles"
HER = PAPER_BUNDLES / "PickAndMove-her-seed0.tar.gz"
HER_PARAMNOISE = PAPER_BUNDLES / "PickAndMove-her_paramnoise-seed0.tar.gz"
PICK_AND_MOVE_CELL = [
    "tasks=[workbench/PickAndMove-v0]",
    "methods=[her, her_paramnoise]",
    "seeds=[0]",
    "experiments={}",
    "timing=null",
]
"""The ``paper`` profile narrowed to the two runs above (what ``report`` draws of them)."""

Edit = Callable[[bytes], bytes]


def members(bundle: Path) -> dict[str, bytes]:
    with tarfile.open(bundle) as tar:
        return {m.name: tar.extractfile(m).read() for m in tar if m.isfile()}


def json_edit(change: Callable[[Any], Any]) -> Edit:
    """An edit of a JSON member: ``change(document)`` returns the new document."""
    return lambda data: json.dumps(change(json.loads(data))).encode()


def forge(
    source: Path,
    target: Path,
    edits: Mapping[str, Edit],
    relist: bool = True,
    extra: Mapping[str, bytes] | None = None,
) -> Path:
    """``source`` with each member whose name ends in a key of ``edits`` rewritten, and the
    members of ``extra`` added; with ``relist``, ``bundle.json`` lists them as they now are."""
    files = members(source)
    for name in list(files):
        for suffix, edit in edits.items():
            if name != INDEX and name.endswith(suffix):
                files[name] = edit(files[name])
    files.update(extra or {})
    index = json.loads(files.pop(INDEX))
    if INDEX in edits:
        index = json.loads(edits[INDEX](json.dumps(index).encode()))
    if relist:
        for entry in index["stages"].values():
            prefix = f"stages/{entry['identity']}/"
            for name, data in files.items():
                if name.startswith(prefix):
                    entry["files"][name.removeprefix(prefix)] = {
                        "bytes": len(data),
                        "sha256": hashlib.sha256(data).hexdigest(),
                    }
    write_members(target, {INDEX: json.dumps(index).encode(), **files})
    return target


def write_members(target: Path, files: Mapping[str, bytes]) -> None:
    with tarfile.open(target, "w:gz") as tar:
        for name, data in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))


def stage_member(bundle: Path, file: str) -> str:
    """The member name of ``file`` of the bundle's first stage."""
    return next(name for name in members(bundle) if name.endswith(f"/{file}"))


def truncated(source: Path, target: Path, fraction: float, *, inside_gzip: bool) -> Path:
    """``source`` cut to ``fraction`` of its length: of the gzip stream itself, or (with
    ``inside_gzip``) of the tar inside it, compressed whole again (short member data)."""
    data = source.read_bytes()
    if inside_gzip:
        tar = gzip.decompress(data)
        target.write_bytes(gzip.compress(tar[: int(len(tar) * fraction)]))
    else:
        target.write_bytes(data[: int(len(data) * fraction)])
    return target


JUNK: list[Any] = [
    None,
    "x",
    -1,
    2**70,
    1.5,
    True,
    [],
    {},
    [[1, 2, 3]],
    "\x1b[2J",
    "a" * 10_000,
    [[0, "x"]],
    [[-5, 1.0]],
    [[2**62, 1.0]],
    {"a": {"b": {"c": {}}}},
]


def damaged_record(rng: random.Random) -> Edit:
    """A seeded random damage of an MLflow record (``mlflow-run.json``): a key dropped, a
    value replaced by junk at any depth, or the document made no JSON object at all."""

    def change(data: bytes) -> bytes:
        kind = rng.choice(["drop", "replace", "replace", "nested", "text", "deep"])
        if kind == "text":
            return rng.choice([b"", b"not json", b"\xff\xfe", b"[1, 2]", b"null"])
        if kind == "deep":
            depth = rng.choice([100, 5_000, 100_000])
            return b"[" * depth + b"]" * depth
        record = json.loads(data)
        key = rng.choice(sorted(record))
        if kind == "drop":
            del record[key]
        elif kind == "replace":
            record[key] = rng.choice(JUNK)
        elif isinstance(record[key], dict) and record[key]:
            inner = rng.choice(sorted(record[key]))
            record[key][inner] = rng.choice(JUNK)
        else:
            record[key] = rng.choice(JUNK)
        return json.dumps(record).encode()

    return change

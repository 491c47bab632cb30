"""Skill-library bundles: export, import into a fresh home, refusal of a bundle that does not
match, and the shipped paper library seeding a home so that no skill stage runs."""

from __future__ import annotations

import hashlib
import io
import json
import tarfile

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import TINY_LIBRARY, run_cli
from workbench.cli import main
from workbench.config import load_config
from workbench.models.skill_model import MODEL_FILE, load_skill_model
from workbench.pipeline.artifacts import MANIFEST as MANIFEST_NAME
from workbench.pipeline.bundle import INDEX
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.pipeline.skill_bundle import shipped_bundles

# T large enough that float16 applies to some of its matrices (128 x 128)
LIBRARY = [
    *(o for o in TINY_LIBRARY if "successor_hidden" not in o),
    "skills.models.successor_hidden=[128,128]",
]


@pytest.fixture(scope="module")
def tiny_library(tmp_path_factory):
    """A home holding the smoke profile's library at a tiny budget, and its float16 bundle."""
    root = tmp_path_factory.mktemp("library")
    home, bundle = root / "home", root / "tiny.tar.gz"
    for args in (
        ["skills", "fit", "smoke", *LIBRARY],
        ["skills", "export", "smoke", str(bundle), *LIBRARY, "--precision", "float16"],
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(["--home", str(home), *args])
        assert exit_info.value.code == 0
    return home, bundle


def _plan(out: str) -> dict[str, str]:
    """Stage name -> its 'cached' cell, from a --dry-run's plan table."""
    rows = {}
    for line in out.splitlines():
        cells = [cell.strip() for cell in line.strip("│ ").split("│")]
        if len(cells) == 3 and cells[0].startswith(("skills/", "train/", "timing", "report")):
            rows[cells[0]] = cells[2]
    return rows


@pytest.mark.slow
def test_imported_library_is_reused_and_its_collection_not_needed(tiny_library, tmp_path, capsys):
    import os

    _, bundle = tiny_library
    home = str(tmp_path / "fresh")
    # what imports killed with SIGKILL left behind: a dead process's goes, a live one's stays
    abandoned, running = (
        tmp_path / "fresh" / "stages" / f".import-{p}-x" for p in (0, os.getpid())
    )
    for scratch in (abandoned, running):
        (scratch / "stages").mkdir(parents=True)
    code, out, err = run_cli(["--home", home, "skills", "import", str(bundle)], capsys)
    assert code == 0, err
    assert out.count("imported") == 6  # train and fit of three skills; no records
    assert not abandoned.exists() and running.exists()
    with tarfile.open(bundle) as tar:
        index = json.load(tar.extractfile(INDEX))
    assert index["precision"] == "float16"
    assert 0.0 <= index["precision_check"]["first_step_agreement"] <= 1.0

    code, out, err = run_cli(
        ["--home", home, "run-pipeline", "smoke", "--dry-run", *LIBRARY], capsys
    )
    assert code == 0, err
    plan = _plan(out)
    skill_rows = {name: cell for name, cell in plan.items() if name.startswith("skills/")}
    assert len(skill_rows) == 9
    assert {n for n, c in skill_rows.items() if c == "yes"} == {
        f"skills/{s}/{step}" for s in ("transit", "grasp", "transfer") for step in ("train", "fit")
    }
    assert {c for n, c in skill_rows.items() if n.endswith("/collect")} == {"not needed"}

    for path in sorted((tmp_path / "fresh" / "stages").glob(f"*/{MODEL_FILE}")):
        weights = torch.load(path, weights_only=True)["weights"]
        assert weights["successor.2.weight"].dtype == torch.float16
        assert weights["input_mean"].dtype == torch.float32
        original = tiny_library[0] / "stages" / path.parent.name / MODEL_FILE
        (_, half), (_, full) = load_skill_model(path), load_skill_model(original)
        states, goals = torch.randn(64, full.state_dim), torch.randn(64, 3)
        (half_final, half_u), (full_final, full_u) = (
            half.predict(states, goals),
            full.predict(states, goals),
        )
        assert torch.allclose(half_u, full_u, atol=1e-2) and not torch.equal(half_final, full_final)

    code, out, _ = run_cli(["--home", home, "skills", "import", str(bundle)], capsys)
    assert code == 0 and out.count("already present") == 6
    # without the records, the report gives the scores the fit stages wrote
    code, out, err = run_cli(
        ["--home", home, "skills", "report", "smoke", "--json", *LIBRARY], capsys
    )
    assert code == 0, err
    assert all("rmse_cm/object/model" in row for row in json.loads(out)["skills"].values())


def _rewritten(bundle, target, change):
    """A copy of ``bundle`` with ``change(name, data) -> (name, data)`` applied per member."""
    with tarfile.open(bundle) as source, tarfile.open(target, "w:gz") as copy:
        for member in source:
            name, data = change(member.name, source.extractfile(member).read())
            info = tarfile.TarInfo(name)
            info.size = len(data)
            copy.addfile(info, io.BytesIO(data))
    return target


def _flip_a_policy_byte(name, data):
    if name.endswith("policy.pt"):
        data = data[:-1] + bytes([data[-1] ^ 1])
    return name, data


def _relabel_a_manifest(name, data):
    if name.endswith("manifest.json") and INDEX not in name:
        manifest = json.loads(data)
        manifest["config"]["seed"] = 7
        data = json.dumps(manifest).encode()
    return name, data


def _escape_the_cache(name, data):
    return ("../../escaped" if name.endswith("metrics.json") else name), data


def _indexed(edit):
    """A change of ``bundle.json`` alone: ``edit(index)`` on its first listed stage."""

    def change(name, data):
        if name == INDEX:
            index = json.loads(data)
            edit(next(iter(index["stages"].values())))
            data = json.dumps(index).encode()
        return name, data

    return change


def _nest_the_index(name, data):
    return name, (b"[" * 200_000 + b"]" * 200_000 if name == INDEX else data)


NOT_UTF8 = b"\xff\xfe not text"


def _a_manifest_of_bytes():
    """The first stage's manifest replaced by bytes that are not UTF-8, its checksum right
    (``bundle.json`` comes first, so it names the manifest to replace)."""
    replaced = []

    def change(name, data):
        if name == INDEX:
            index = json.loads(data)
            first = next(iter(index["stages"].values()))
            replaced.append(f"stages/{first['identity']}/{MANIFEST_NAME}")
            sha = hashlib.sha256(NOT_UTF8).hexdigest()
            first["files"][MANIFEST_NAME].update(bytes=len(NOT_UTF8), sha256=sha)
            return name, json.dumps(index).encode()
        return name, (NOT_UTF8 if name in replaced else data)

    return change


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (_flip_a_policy_byte, "does not match its checksum"),
        (_relabel_a_manifest, "its bundle.json lists"),  # its size changed with it
        (_escape_the_cache, "does not list as a file"),
        (_nest_the_index, "cannot be read (RecursionError"),
        (_indexed(lambda e: e["files"].update({MANIFEST_NAME: "x"})), "should be a valid dict"),
        (_indexed(lambda e: e["files"].update({"/etc/passwd": {}})), "no relative path inside"),
        (_indexed(lambda e: e["files"].update({"": {}})), "no relative path inside"),
        (_indexed(lambda e: e["files"][MANIFEST_NAME].update(bytes=1)), "its bundle.json lists 1"),
        (_a_manifest_of_bytes(), "cannot be read (UnicodeDecodeError"),
    ],
)
@pytest.mark.slow
def test_a_bundle_that_does_not_match_is_refused_whole(
    tiny_library, tmp_path, capsys, change, message
):
    _, bundle = tiny_library
    bad = _rewritten(bundle, tmp_path / "bad.tar.gz", change)
    home = tmp_path / "fresh"
    code, _, err = run_cli(["--home", str(home), "skills", "import", str(bad)], capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    stages = home / "stages"
    assert not stages.exists() or [p for p in stages.iterdir() if not p.name.startswith(".")] == []
    assert not (tmp_path / "escaped").exists()


@pytest.mark.slow
def test_a_manifest_whose_identity_was_forged_is_refused(tiny_library, tmp_path, capsys):
    """Checksums recomputed after the edit: the identity, recomputed from the manifest, is
    what catches a stage passed off under another stage's identity."""
    from workbench.pipeline.bundle import write_bundle

    home, _ = tiny_library
    stages = stage_order(build_stages(load_config(PipelineConfig, "smoke", LIBRARY)))
    identities = stage_identities(stages)
    name = "skills/grasp/train"
    staged = tmp_path / "staged"
    forged = staged / identities[name]
    forged.mkdir(parents=True)
    manifest = json.loads((home / "stages" / identities[name] / "manifest.json").read_text())
    manifest["config"]["seed"] = 7
    (forged / "manifest.json").write_text(json.dumps(manifest))
    bundle = tmp_path / "forged.tar.gz"
    write_bundle(staged, {name: identities[name]}, bundle, {})
    code, _, err = run_cli(["--home", str(tmp_path / "h"), "skills", "import", str(bundle)], capsys)
    assert code == 2 and "with identity" in err, err


def test_export_refuses_an_unfinished_library_and_a_bad_precision(tmp_path, capsys):
    home = str(tmp_path / "empty")
    target = str(tmp_path / "lib.tar.gz")
    code, _, err = run_cli(["--home", home, "skills", "export", "paper", target], capsys)
    assert code == 2 and "skill stages not finished" in err
    code, _, err = run_cli(
        ["--home", home, "skills", "export", "paper", target, "--precision", "int8"], capsys
    )
    assert code == 2 and "precision 'int8'" in err


def test_shipped_paper_library_leaves_no_skill_stage_to_run(tmp_path, capsys):
    assert "paper" in shipped_bundles(), "pipelines/skills/paper.tar.gz ships with the workbench"
    home = str(tmp_path / "home")
    code, out, _ = run_cli(["--home", home, "run-pipeline", "quick", "--dry-run"], capsys)
    assert code == 0 and "9 skill stage(s) not cached" in out
    assert "'workbench skills import paper' puts the shipped library in place" in out
    code, _, err = run_cli(["--home", home, "skills", "import", "paper"], capsys)
    assert code == 0, err
    code, out, err = run_cli(["--home", home, "run-pipeline", "quick", "--dry-run"], capsys)
    assert code == 0, err
    plan = _plan(out)
    skill_rows = [cell for name, cell in plan.items() if name.startswith("skills/")]
    assert len(skill_rows) == 9 and set(skill_rows) <= {"yes", "not needed"}
    assert [cell for name, cell in plan.items() if name.startswith("train/")] == ["no"] * 8
    assert "skill stage(s) not cached" not in out


JSON_LEAVES = st.none() | st.booleans() | st.integers(-2, 2**40) | st.text(max_size=12)
JSON_VALUES = st.recursive(
    JSON_LEAVES,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)
MEMBER_EDITS = st.sampled_from(["truncate", "flip", "drop", "rename", "empty"])


def _fuzzed(edits, index_edit):
    """A change: ``edits`` (member number -> edit) on the bundle's members, and
    ``index_edit`` = (key, value) set in ``bundle.json``'s first listed stage (or None)."""
    seen = []

    def change(name, data):
        seen.append(name)
        edit = edits.get(len(seen) - 1)
        if name == INDEX and index_edit is not None:
            index = json.loads(data)
            key, value = index_edit
            next(iter(index["stages"].values()))[key] = value
            data = json.dumps(index).encode()
        if edit == "truncate":
            data = data[: len(data) // 2]
        elif edit == "flip" and data:
            data = bytes([data[0] ^ 0xFF]) + data[1:]
        elif edit == "empty":
            data = b""
        elif edit == "rename":
            name = name + ".moved"
        return name, data

    return change


@pytest.mark.slow
@given(
    edits=st.dictionaries(st.integers(0, 30), MEMBER_EDITS, max_size=3),
    index_edit=st.none()
    | st.tuples(st.sampled_from(["identity", "files", "stage", "kind", "nonsense"]), JSON_VALUES),
)
@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_fuzzed_bundles_are_imported_or_refused_whole_in_one_line(
    edits, index_edit, tiny_library, tmp_path_factory, capsys
):
    """The tiny library's bundle with random members truncated, flipped, emptied or renamed,
    and a random value in its index: imported whole, or refused in one line (exit 2) with no
    stage written and nothing outside the home."""
    _, bundle = tiny_library
    folder = tmp_path_factory.mktemp("fuzzed-bundle")
    bad = _rewritten(bundle, folder / "bad.tar.gz", _fuzzed(edits, index_edit))
    home = folder / "home"
    code, out, err = run_cli(["--home", str(home), "skills", "import", str(bad)], capsys)
    assert code in (0, 2), (edits, index_edit, err)
    assert "Traceback" not in out + err
    stages = home / "stages"
    written = [p for p in stages.iterdir() if not p.name.startswith(".")] if stages.is_dir() else []
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("workbench: error: "), err
        assert written == [], "a refused bundle writes no stage"
    assert {p.name for p in folder.iterdir()} <= {"bad.tar.gz", "home"}, "nothing outside"

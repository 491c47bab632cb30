"""A run bundle from a stranger: imported whole or not at all, bound to its own content,
bounded in size. Every crafted bundle starts from a real export (two of the paper campaign's
committed bundles) and is either imported whole or refused in one line with exit 2, the home
left as it was: no stage folder, no MLflow run."""

from __future__ import annotations

import json
import random
import shutil
import subprocess
import sys

import pandas as pd
import pytest
from mlflow import MlflowClient

from tests.bundle_forge import (
    HER,
    HER_PARAMNOISE,
    PAPER_BUNDLES,
    PICK_AND_MOVE_CELL,
    damaged_record,
    forge,
    json_edit,
    members,
    stage_member,
    truncated,
)
from tests.conftest import run_cli
from workbench.home import Home
from workbench.pipeline.bundle import IMPORT_RECORD
from workbench.pipeline.run_bundle import RUN_RECORD
from workbench.tracking import Tracker


def _stage_folders(home: Home) -> list[str]:
    if not home.stages.is_dir():
        return []
    return sorted(p.name for p in home.stages.iterdir() if not p.name.startswith("."))


def _runs(home: Home, lifecycle: str = "active") -> list:
    """The home's MLflow runs of every experiment (``active`` or ``deleted`` ones)."""
    if not home.has_tracking_store():
        return []
    client = MlflowClient(home.tracking_uri)
    experiments = [e.experiment_id for e in client.search_experiments()]
    view = 1 if lifecycle == "active" else 2  # mlflow.entities.ViewType
    return list(client.search_runs(experiments, run_view_type=view)) if experiments else []


def _import(home: Home, bundle, capsys, *flags: str) -> tuple[int, str, str]:
    return run_cli(["--home", str(home.root), "runs", "import", str(bundle), *flags], capsys)


def _refused_in_one_line(code: int, out: str, err: str) -> None:
    assert code == 2, (code, out, err)
    assert err.startswith("workbench: error: ") and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in out + err


def _assert_untouched(home: Home) -> None:
    assert _stage_folders(home) == [], "a refused bundle writes no stage"
    assert _runs(home) == [], "a refused bundle leaves no MLflow run"


def _report_curves(home: Home, capsys) -> pd.DataFrame:
    args = ["--home", str(home.root), "report", "paper", *PICK_AND_MOVE_CELL]
    code, _, err = run_cli(args, capsys)
    assert code == 0, err
    return pd.read_csv(home.root / "reports" / "paper" / "curves.csv")


def _imported_run(home: Home, stage: str) -> str:
    """The MLflow run the import of the bundle's stage folder ``stage`` created."""
    return json.loads((home.stages / stage / IMPORT_RECORD).read_text())["run_id"]


HER_STAGE = stage_member(HER, "manifest.json").split("/")[1]
HER_PARAMNOISE_STAGE = stage_member(HER_PARAMNOISE, "manifest.json").split("/")[1]


@pytest.mark.parametrize("seed", range(16))
def test_a_damaged_run_record_is_imported_whole_or_refused_with_the_home_as_it_was(
    seed, home, tmp_path, capsys
):
    """A seeded random damage of the MLflow record (wrong types, missing keys, deep
    nesting, no JSON, steps too large for the store, control characters), listed with its
    right checksum: one line and the home untouched, or a whole import."""
    bad = forge(HER, tmp_path / "bad.tar.gz", {RUN_RECORD: damaged_record(random.Random(seed))})
    code, out, err = _import(home, bad, capsys)
    if code == 0:
        assert _stage_folders(home) == [HER_STAGE] and len(_runs(home)) == 1
        assert _runs(home)[0].info.status == "FINISHED"
        return
    _refused_in_one_line(code, out, err)
    _assert_untouched(home)
    # the good bundle then imports whole, and the report draws it
    code, out, err = _import(home, HER, capsys)
    assert code == 0 and "imported" in out, err
    assert set(_report_curves(home, capsys)["method"]) == {"her"}


def test_a_failure_while_its_run_is_recreated_leaves_no_stage_and_no_run(home, capsys, monkeypatch):
    """The store refuses a write half-way (a server that went away, a step it cannot hold):
    the run made so far is deleted, no stage reaches the cache, and the next import is whole."""
    from mlflow.exceptions import MlflowException

    from workbench.tracking import Tracker

    logged = Tracker.log_metrics

    def refused(self, run_id, metrics, step):
        if step == 5:
            raise MlflowException("the store went away")
        logged(self, run_id, metrics, step)

    monkeypatch.setattr(Tracker, "log_metrics", refused)
    code, out, err = _import(home, HER, capsys)
    _refused_in_one_line(code, out, err)
    assert "the store went away" in err
    assert _stage_folders(home) == [] and _runs(home) == [] and len(_runs(home, "deleted")) == 1
    monkeypatch.setattr(Tracker, "log_metrics", logged)
    code, out, err = _import(home, HER, capsys)
    assert code == 0 and "imported" in out, err
    assert _stage_folders(home) == [HER_STAGE] and len(_runs(home)) == 1


KILLED_IMPORT = """
import os, sys
import workbench.pipeline.run_bundle as run_bundle
from workbench.cli import main
run_bundle.publish_stages = lambda *args, **kwargs: os._exit(9)  # SIGKILL's effect
main(["--home", sys.argv[1], "runs", "import", sys.argv[2]])
"""


def test_an_import_killed_between_its_runs_and_the_cache_is_cleaned_up_by_the_next(home, capsys):
    """Killed after its MLflow run was made, before its stage reached the cache: the run is
    left pending; the next import deletes it and imports whole, with one run per stage."""
    done = subprocess.run(
        [sys.executable, "-c", KILLED_IMPORT, str(home.root), str(HER)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 9, done.stderr
    left = _runs(home)
    assert _stage_folders(home) == [] and len(left) == 1
    assert left[0].data.tags["workbench.import.state"] == "pending"
    code, out, err = _import(home, HER, capsys)
    assert code == 0 and "imported" in out, err
    active = _runs(home)
    assert len(active) == 1 and active[0].info.run_id != left[0].info.run_id
    assert active[0].data.tags["workbench.import.state"] == "done"
    assert [r.info.run_id for r in _runs(home, "deleted")] == [left[0].info.run_id]


def test_a_manifest_naming_another_run_of_the_home_binds_nothing_to_it(home, tmp_path, capsys):
    """A her bundle whose manifest names the run of the home's her_paramnoise stage: the
    import makes her a run of its own, and the report draws each method from its own run."""
    assert _import(home, HER_PARAMNOISE, capsys)[0] == 0
    other = _imported_run(home, HER_PARAMNOISE_STAGE)
    before = _report_curves(home, capsys)

    def naming_other(manifest):
        return {**manifest, "run_id": other}

    forged = forge(HER, tmp_path / "forged.tar.gz", {"manifest.json": json_edit(naming_other)})
    code, out, err = _import(home, forged, capsys)
    assert code == 0 and "imported" in out, err
    own = _imported_run(home, HER_STAGE)
    assert own != other
    curves = _report_curves(home, capsys)
    assert set(curves[curves["method"] == "her"]["run_id"]) == {own}
    kept = curves[curves["method"] == "her_paramnoise"].reset_index(drop=True)
    pd.testing.assert_frame_equal(kept, before.reset_index(drop=True))


def test_a_record_carrying_another_runs_tags_speaks_only_for_its_own_stage(home, tmp_path, capsys):
    """A one-stage her bundle whose record carries her_paramnoise's identifying tags and a
    forged success of 1.0: its run is tagged from its own manifest (her), and the report's
    her_paramnoise line is the genuine one."""
    assert _import(home, HER_PARAMNOISE, capsys)[0] == 0
    genuine = json.loads(members(HER_PARAMNOISE)[stage_member(HER_PARAMNOISE, RUN_RECORD)])

    def posing(record):
        history = record["metrics"]["test/success_rate"]
        return {
            **record,
            "tags": genuine["tags"],
            "metrics": {**record["metrics"], "test/success_rate": [[s, 1.0] for s, _ in history]},
        }

    forged = forge(HER, tmp_path / "posing.tar.gz", {RUN_RECORD: json_edit(posing)})
    assert _import(home, forged, capsys)[0] == 0
    tags = {r.info.run_id: r.data.tags for r in _runs(home)}[_imported_run(home, HER_STAGE)]
    assert (tags["method"], tags["workbench.hash"]) == ("her", HER_STAGE)
    curves = _report_curves(home, capsys)
    paramnoise = curves[curves["method"] == "her_paramnoise"]
    assert paramnoise["success"].tolist() == [v for _, v in genuine["metrics"]["test/success_rate"]]
    assert set(curves[curves["method"] == "her"]["success"]) == {1.0}  # its own claim, alone


def test_another_runs_policy_under_a_genuine_manifest_is_refused(home, tmp_path, capsys):
    """her_paramnoise's policy in her's bundle, listed in bundle.json with its checksum: the
    manifest's own hash of its policy refuses it."""
    policy = members(HER_PARAMNOISE)[stage_member(HER_PARAMNOISE, "policy.pt")]
    forged = forge(HER, tmp_path / "swapped.tar.gz", {"/policy.pt": lambda _: policy})
    code, out, err = _import(home, forged, capsys)
    _refused_in_one_line(code, out, err)
    assert "'policy.pt' does not match its checksum in its manifest's own listing" in err
    _assert_untouched(home)


def test_imported_runs_record_where_they_came_from(home, capsys):
    import hashlib

    assert _import(home, HER, capsys)[0] == 0
    (run,) = _runs(home)
    tags = run.data.tags
    assert tags["workbench.import.bundle_sha256"] == hashlib.sha256(HER.read_bytes()).hexdigest()
    assert tags["workbench.import.exported_by"] == "vm"  # the campaign's host, from its manifest
    assert {"workbench.import.imported", "workbench.import.importer_version"} <= set(tags)
    record = json.loads((home.stages / HER_STAGE / IMPORT_RECORD).read_text())
    assert record["bundle_sha256"] == tags["workbench.import.bundle_sha256"]
    assert record["run_id"] == run.info.run_id


def test_a_bundle_over_the_extraction_cap_is_refused_before_it_unpacks(home, tmp_path, capsys):
    """The cap holds on the listed sizes: an honestly listed 2 MiB member against a 1 MiB cap,
    and a real bundle against a cap below it; the flag raises the cap."""
    extra = {f"stages/{HER_STAGE}/big": bytes(2 << 20)}
    big = forge(HER, tmp_path / "big.tar.gz", {}, extra=extra)
    for bundle in (big, PAPER_BUNDLES / "TakeAOutOfB-herlase-seed0.tar.gz"):  # 1.03 MiB
        code, out, err = _import(home, bundle, capsys, "--max-unpacked-mib", "1")
        _refused_in_one_line(code, out, err)
        assert "over the limit of 1 MiB; pass --max-unpacked-mib" in err
        _assert_untouched(home)
    code, out, err = _import(home, big, capsys, "--max-unpacked-mib", "3")
    assert code == 0, err


@pytest.mark.parametrize(
    ("fraction", "inside_gzip"),
    [(f, False) for f in (0.0, 0.05, 0.5, 0.97, 0.9999)] + [(f, True) for f in (0.05, 0.5, 0.9)],
)
def test_a_truncated_bundle_is_one_line(home, tmp_path, capsys, fraction, inside_gzip):
    """Cut gzip streams (the trailer alone included) and short member data (a tar cut inside
    a member, compressed whole): one line and exit 2 (an ``EOFError`` is no Ctrl-C), the home
    as it was."""
    cut = truncated(HER, tmp_path / "cut.tar.gz", fraction, inside_gzip=inside_gzip)
    code, out, err = _import(home, cut, capsys)
    _refused_in_one_line(code, out, err)
    _assert_untouched(home)


@pytest.mark.parametrize(
    ("member", "change", "message"),
    [
        ("manifest.json", lambda m: {**m, "metrics": "x"}, "metrics"),
        ("manifest.json", lambda m: {**m, "seconds": -1}, "seconds"),
        ("manifest.json", lambda m: {**m, "host": "\x1b[2J"}, "control characters"),
        ("manifest.json", lambda m: {**m, "inputs": [1]}, "inputs"),
        ("manifest.json", lambda m: {**m, "pid": "1"}, "pid"),
        ("manifest.json", lambda m: {**m, "stage": "x" * 10_000}, "(10,"),
        ("bundle.json", lambda i: {**i, "experiment": "pa\x07per"}, "not allowed"),
        ("bundle.json", lambda i: {**i, "format": "1"}, "has format '1'"),
        (RUN_RECORD, lambda r: {**r, "run_id": "../../x"}, "run_id"),
        (RUN_RECORD, lambda r: {**r, "metrics": {"m": [[2**62, 1.0]]}}, "less than or equal"),
    ],
)
def test_every_field_an_import_reads_is_checked(home, tmp_path, capsys, member, change, message):
    bad = forge(HER, tmp_path / "bad.tar.gz", {member: json_edit(change)})
    code, out, err = _import(home, bad, capsys)
    _refused_in_one_line(code, out, err)
    assert message in err and len(err) < 1_200, err
    _assert_untouched(home)


def _without_by_start(record):
    return {
        **record,
        "metrics": {k: v for k, v in record["metrics"].items() if "by_start" not in k},
    }


def _verify(home: Home, capsys, *targets) -> tuple[int, str, str]:
    args = ["--home", str(home.root), "runs", "verify", *map(str, targets), "--episodes", "20"]
    return run_cli(args, capsys)


def test_runs_verify_flags_a_curve_its_policy_cannot_reproduce(home, tmp_path, capsys):
    """A genuine HERLASE run's last test point (0.9 of 20) against 20 fresh episodes:
    reproduced. The same bundle claiming 0.0, and HER's claiming 1.0: not, exit 1."""
    herlase = PAPER_BUNDLES / "PutAInsideB-herlase-seed0.tar.gz"
    genuine = forge(
        herlase, tmp_path / "genuine.tar.gz", {RUN_RECORD: json_edit(_without_by_start)}
    )

    def claiming(value):
        def change(record):
            record = _without_by_start(record)
            history = record["metrics"]["test/success_rate"]
            history[-1] = [history[-1][0], value]
            return record

        return json_edit(change)

    low = forge(herlase, tmp_path / "low.tar.gz", {RUN_RECORD: claiming(0.0)})
    high = forge(HER, tmp_path / "high.tar.gz", {RUN_RECORD: claiming(1.0)})
    code, out, err = _verify(home, capsys, genuine)
    assert code == 0 and "reproduced" in out and "NOT" not in out, out + err
    code, out, err = _verify(home, capsys, low, high)
    assert code == 1 and out.count("NOT REPRODUCED") == 2, out
    assert "2 claim(s) the runs' own policies cannot reproduce" in err
    assert _stage_folders(home) == [], "verifying a bundle imports nothing"


@pytest.mark.slow
def test_runs_verify_evaluates_the_seeded_starts_a_run_claims_again(home, tmp_path, capsys):
    """HER's 200 seeded table starts (0 of 200 logged) evaluated again: the same count; the
    bundle claiming 100 of them: not reproduced. An imported run is verified by its id."""

    def half_solved(record):
        key = "by_start/200-episodes-seed-0/from_the_table/success"
        return {**record, "metrics": {**record["metrics"], key: [[0, 0.5]]}}

    forged = forge(HER, tmp_path / "forged.tar.gz", {RUN_RECORD: json_edit(half_solved)})
    code, out, _ = _verify(home, capsys, forged)
    assert code == 1, out
    row = next(line for line in out.splitlines() if "200 seeded starts" in line)
    assert "100 / 200" in row and "0 / 200" in row and "NOT REPRODUCED" in row
    assert _import(home, HER, capsys)[0] == 0
    code, out, err = _verify(home, capsys, _imported_run(home, HER_STAGE))
    assert code == 0 and out.count("reproduced") == 2, out + err


def test_a_home_whose_database_was_moved_aside_gets_its_runs_back_on_import(home, capsys):
    """The fix a damaged database's message gives (move it aside): the stages stay cached,
    and importing their bundles again makes their MLflow runs anew, which the report draws."""
    assert _import(home, HER, capsys)[0] == 0
    (home.root / "mlflow.db").rename(home.root / "mlflow.db.aside")

    def workbench(*args: str) -> subprocess.CompletedProcess:  # a fresh process, as a user's
        command = [sys.executable, "-m", "workbench", "--home", str(home.root), *args]
        return subprocess.run(command, capture_output=True, text=True, timeout=300)

    done = workbench("runs", "import", str(HER))
    assert done.returncode == 0 and "run restored" in done.stdout, done.stdout + done.stderr
    done = workbench("report", "paper", *PICK_AND_MOVE_CELL)
    assert done.returncode == 0, done.stderr
    curves = pd.read_csv(home.root / "reports" / "paper" / "curves.csv")
    assert set(curves["method"]) == {"her"} and len(curves) == 10


@pytest.mark.parametrize("target", ["a-folder.tar.gz", "no-folder/x.tar.gz", "x.zip"])
def test_an_export_to_a_path_it_cannot_write_is_one_line(home, tmp_path, capsys, target):
    assert _import(home, HER, capsys)[0] == 0
    (tmp_path / "a-folder.tar.gz").mkdir()
    args = ["--home", str(home.root), "runs", "export", "paper", str(tmp_path / target)]
    code, out, err = run_cli([*args, *PICK_AND_MOVE_CELL, "methods=[her]"], capsys)
    _refused_in_one_line(code, out, err)
    assert "bundle path" in err


needs_ssh_keygen = pytest.mark.skipif(
    shutil.which("ssh-keygen") is None, reason="ssh-keygen (openssh-client) is not installed"
)


@needs_ssh_keygen
def test_a_lab_imports_only_bundles_its_members_signed(home, tmp_path, capsys):
    """Exported with --sign, imported with --trusted: the signer's principal is recorded; an
    unsigned bundle, one signed by a key not listed, and one changed after signing are
    refused in one line with the home as it was."""
    keys = {}
    for name in ("alice", "mallory"):
        subprocess.run(
            ["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", name, "-f", tmp_path / name],
            check=True,
            timeout=60,
        )
        keys[name] = tmp_path / name
    allowed = tmp_path / "allowed_signers"
    allowed.write_text(f"alice@lab {(tmp_path / 'alice.pub').read_text()}")
    source = Home.resolve(tmp_path / "source")
    assert _import(source, HER, capsys)[0] == 0
    signed = {}
    for name, key in keys.items():
        signed[name] = tmp_path / f"{name}.tar.gz"
        args = ["--home", str(source.root), "runs", "export", "paper", str(signed[name])]
        code, out, err = run_cli([*args, *PICK_AND_MOVE_CELL, "--sign", str(key)], capsys)
        assert code == 0 and "signed: " in out, err
    changed = tmp_path / "changed.tar.gz"
    changed.write_bytes(signed["alice"].read_bytes() + b"\0")
    (tmp_path / "changed.tar.gz.sig").write_bytes((tmp_path / "alice.tar.gz.sig").read_bytes())
    for bundle, message in (
        (HER, "has no signature"),
        (signed["mallory"], "does not list"),
        (changed, "does not match its content"),
    ):
        code, out, err = _import(home, bundle, capsys, "--trusted", str(allowed))
        _refused_in_one_line(code, out, err)
        assert message in err, err
        _assert_untouched(home)
    code, out, err = _import(home, signed["alice"], capsys, "--trusted", str(allowed))
    assert code == 0 and "imported" in out, err
    (run,) = _runs(home)
    assert run.data.tags["workbench.import.signed_by"] == "alice@lab"


def test_a_pipeline_reusing_an_imported_stage_names_the_run_its_import_made(home, capsys):
    """The imported HER run, reused by a pipeline of its cell: the parent run's
    ``reused.json`` names the run the import made in this home, not the exporting home's."""
    assert _import(home, HER, capsys)[0] == 0
    cell = ["tasks=[workbench/PickAndMove-v0]", "methods=[her]", "seeds=[0]", "experiments={}"]
    args = ["--home", str(home.root), "run-pipeline", "paper", *cell, "report=false"]
    code, _, err = run_cli([*args, "timing=null"], capsys)
    assert code == 0, err
    (parent,) = [r for r in _runs(home) if r.data.tags.get("workbench.kind") == "pipeline"]
    reused = Tracker(home.tracking_uri).read_dict(parent.info.run_id, "reused.json")
    (entry,) = reused.values()
    assert entry["run_id"] == _imported_run(home, HER_STAGE)
    manifest = json.loads((home.stages / HER_STAGE / "manifest.json").read_text())
    assert manifest["run_id"] != entry["run_id"], "the manifest keeps the exporter's run"

"""Stores damaged from outside, and stores that half-answer: the Optuna journal (random bytes,
a bad line in the middle, a folder in its place, a last line cut by a kill), the home's MLflow
database left mid-migration by a kill, homes that are symlink loops or too long, a tracking
server that answers /health but hangs on its API, a database tracking URI with a wrong
password. Each ends in one line and exit 2, or in a clean recovery."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, HTTPServer
from socketserver import ThreadingMixIn

import optuna
import pytest

from tests.conftest import run_cli
from workbench.home import Home
from workbench.study.storage import JOURNAL_FILE, open_storage

POSTGRES = os.environ.get("WORKBENCH_TEST_POSTGRES")


def _journal_of_three_trials(home: Home):
    """A real journal: a study of three finished trials, written by Optuna itself."""
    study = optuna.create_study(storage=open_storage(home), study_name="s")
    study.optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=3)
    return home.optuna / JOURNAL_FILE


def _one_line(code: int, out: str, err: str, *needles: str) -> None:
    assert code == 2 and err.startswith("workbench: error: "), (code, out, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in out + err, err
    for needle in needles:
        assert needle in err, err


def _random_bytes(data: bytes) -> bytes:
    return random.Random(0).randbytes(len(data))


def _bad_middle_line(data: bytes) -> bytes:
    lines = data.split(b"\n")
    lines[1] = b'{"op_code": 0, "worker_id": "x", "study_name'  # cut, then written over
    return b"\n".join(lines)


@pytest.mark.parametrize(
    ("damage", "needle"),
    [(_random_bytes, "damaged at line"), (_bad_middle_line, "damaged at line 2 of")],
)
@pytest.mark.parametrize("command", ["show", "run"])
def test_a_damaged_study_journal_is_one_line_naming_it(home, capsys, damage, needle, command):
    journal = _journal_of_three_trials(home)
    journal.write_bytes(damage(journal.read_bytes()))
    before = journal.read_bytes()
    args = {"show": ["study", "show", "s"], "run": ["study", "run", "branching_factor"]}[command]
    code, out, err = run_cli(["--home", str(home.root), *args], capsys)
    _one_line(code, out, err, f"the study journal '{journal}'", needle, "move it aside")
    assert journal.read_bytes() == before, "a damaged journal is left as it is"


def test_a_folder_in_the_journals_place_is_one_line(home, capsys):
    (home.create().optuna / JOURNAL_FILE).mkdir()
    code, out, err = run_cli(["--home", str(home.root), "study", "show", "s"], capsys)
    _one_line(code, out, err, "is not a file (a folder?)")


def test_a_journal_cut_mid_line_is_recovered_and_the_cut_kept_aside(home, capsys):
    """A kill mid-write leaves half a record: it is moved into a file of its own, the journal
    ends at its last whole record, Optuna reads every trial before it, and the next record
    appended is a line of its own."""
    journal = _journal_of_three_trials(home)
    whole = journal.read_bytes()
    journal.write_bytes(whole + b'{"op_code": 6, "worker_id": "cut-he')
    storage = open_storage(home)
    assert journal.read_bytes() == whole
    (aside,) = home.optuna.glob(f"{JOURNAL_FILE}.cut-*")
    assert aside.read_bytes() == b'{"op_code": 6, "worker_id": "cut-he'
    study = optuna.load_study(study_name="s", storage=storage)
    assert len(study.trials) == 3
    study.optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=1)
    assert len(optuna.load_study(study_name="s", storage=open_storage(home)).trials) == 4


def test_a_journal_of_bytes_without_a_line_is_one_line(home, capsys):
    (home.create().optuna / JOURNAL_FILE).write_bytes(b"\xff\x00 no journal")
    code, out, err = run_cli(["--home", str(home.root), "study", "show", "s"], capsys)
    _one_line(code, out, err, "that are no record")


KILLED_MIGRATION = """
import os, sys
from sqlalchemy import event
from sqlalchemy.engine import Engine
from workbench.tracking import initialise_store

@event.listens_for(Engine, "after_cursor_execute")
def killed(conn, cursor, statement, *args):
    if "CREATE TABLE _alembic_tmp_" in statement:
        os._exit(9)  # SIGKILL's effect, the migration's temporary table left behind

initialise_store(sys.argv[1])
"""


def test_a_home_whose_database_migration_was_killed_is_recovered(tmp_path, capsys):
    """A kill inside MLflow's schema migration of a new home leaves its temporary table;
    the next command drops it and the migration completes."""
    import sqlite3

    home = Home.resolve(tmp_path / "home").create()
    done = subprocess.run(
        [sys.executable, "-c", KILLED_MIGRATION, home.tracking_uri],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 9, done.stderr
    with sqlite3.connect(home.root / "mlflow.db") as connection:
        tables = [n for (n,) in connection.execute("SELECT name FROM sqlite_master")]
    assert any(name.startswith("_alembic_tmp_") for name in tables)
    code, out, err = run_cli(["--home", str(home.root), "runs", "import", _paper("her")], capsys)
    assert code == 0 and "imported" in out, err


def _paper(method: str) -> str:
    from tests.bundle_forge import PAPER_BUNDLES

    return str(PAPER_BUNDLES / f"PickAndMove-{method}-seed0.tar.gz")


@pytest.mark.parametrize("kind", ["loop", "too long", "long name"])
@pytest.mark.parametrize("command", [["config", "smoke"], ["runs", "import", "x.tar.gz"]])
def test_a_home_that_is_no_usable_path_is_one_line(tmp_path, capsys, kind, command):
    if kind == "loop":
        home = tmp_path / "loop"
        home.symlink_to(tmp_path / "loop")
    elif kind == "too long":
        home = tmp_path.joinpath(*["d" * 200] * 25)  # over PATH_MAX (4096)
    else:
        home = tmp_path / ("n" * 300)  # a name over 255 bytes
    code, out, err = run_cli(["--home", str(home), *command], capsys)
    _one_line(code, out, err, "home '")
    assert len(err) < 400, err


@pytest.fixture
def health_but_no_api():
    """An HTTP server that answers /health and never answers anything else."""
    stop = threading.Event()

    class HalfAnswering(BaseHTTPRequestHandler):
        def do_GET(self):
            if self.path.startswith("/health"):
                self.send_response(200)
                self.end_headers()
                self.wfile.write(b"OK")
            else:
                stop.wait(30)

        do_POST = do_GET

        def log_message(self, *args):
            pass

    class Threaded(ThreadingMixIn, HTTPServer):
        daemon_threads = True

    server = Threaded(("127.0.0.1", 0), HalfAnswering)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://u:Pw@127.0.0.1:{server.server_address[1]}"
    stop.set()
    server.shutdown()


def test_a_server_that_answers_health_but_hangs_on_its_api_is_one_line(
    health_but_no_api, tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr("workbench.tracking.API_TIMEOUT_S", 2)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", health_but_no_api)
    started = time.monotonic()
    args = ["--home", str(tmp_path / "h"), "runs", "import", _paper("her")]
    code, out, err = run_cli(args, capsys)
    _one_line(code, out, err, "answers /health but not its API within 2 s")
    assert "Pw" not in out + err
    assert time.monotonic() - started < 60


@pytest.mark.services
@pytest.mark.skipif(POSTGRES is None, reason="WORKBENCH_TEST_POSTGRES is not set")
def test_a_database_tracking_uri_with_a_wrong_password_is_one_line(tmp_path, capsys, monkeypatch):
    assert POSTGRES is not None
    user, _, rest = POSTGRES.partition("@")
    wrong = f"{user.rpartition(':')[0]}:WrongPw@{rest}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", wrong)
    args = ["--home", str(tmp_path / "h"), "runs", "import", _paper("her")]
    code, out, err = run_cli(args, capsys)
    _one_line(code, out, err, "MLflow tracking database", "cannot be opened")
    assert "WrongPw" not in out + err


@pytest.mark.parametrize("seed", range(24))
def test_a_journal_damaged_at_random_is_one_line_or_recovered(home, capsys, seed):
    """A real journal with seeded random damage (bytes flipped, a cut at any point, junk
    appended): `study show` is one line and leaves the journal as it was, or Optuna reads
    the journal (recovered: a cut last record set aside) and the next trial is whole."""
    rng = random.Random(seed)
    journal = _journal_of_three_trials(home)
    data = bytearray(journal.read_bytes())
    kind = rng.choice(["flip", "cut", "append"])
    if kind == "flip":
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    elif kind == "cut":
        del data[rng.randrange(1, len(data)) :]
    else:
        data += rng.randbytes(rng.randint(1, 40))
    journal.write_bytes(bytes(data))
    code, out, err = run_cli(["--home", str(home.root), "study", "show", "s"], capsys)
    if code == 2 and "study journal" in err:
        _one_line(code, out, err, "move it aside")
        assert journal.read_bytes() == bytes(data)
        return
    assert "Traceback" not in out + err, err  # read: the study, or no study named 's'
    storage = open_storage(home)
    if "s" in [summary.study_name for summary in optuna.get_all_study_summaries(storage)]:
        study = optuna.load_study(study_name="s", storage=storage)
        before = len(study.trials)
        study.optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=1)
        assert len(optuna.load_study(study_name="s", storage=open_storage(home)).trials) == (
            before + 1
        )

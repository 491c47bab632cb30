"""Bad input found by probing: each gets one line and exit status 2, and nothing escapes the
home or reveals a password."""

from __future__ import annotations

import datetime
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import run_cli
from workbench.config import find_definition


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("train.ddpg.actor_lr=inf", "'train.ddpg.actor_lr': 'inf' (input should be a finite"),
        ("train.noise.noise_std=.nan", "'train.noise.noise_std': nan (input should be a finite"),
        ("lookahead.search.final_weight=.inf", "(input should be a finite number)"),
        ("train.ddpg.batch_size=true", "'batch_size' takes a number, not true"),
        ("train.epochs=1000000000000", "(input should be less than or equal to 100000)"),
        ("train.ddpg.buffer_size=1000000000000000", "less than or equal to 20000000"),
        (
            "env_kwargs={workbench/PickAndMove-v0: {min_separation: 10}}",
            "min_separation must be in [0, 0.305] m",
        ),
        ("train.episode_length=100000000", "less than or equal to 10000"),
    ],
)
def test_numbers_a_machine_cannot_meet_are_refused(override, message, tmp_path, capsys):
    home = tmp_path / "home"
    code, _, err = run_cli(["--home", str(home), "run-pipeline", "smoke", override], capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not home.exists(), "nothing is written for a refused config"


def test_jobs_beyond_the_bound_are_refused(capsys):
    code, _, err = run_cli(["run-pipeline", "smoke", "--jobs", "10000", "--dry-run"], capsys)
    assert code == 2 and "--jobs" in err and "64" in err


def test_an_empty_home_or_a_file_as_home_is_refused(tmp_path, capsys):
    code, _, err = run_cli(["--home", "", "config", "smoke"], capsys)
    assert code == 2 and "the home is empty" in err
    file = tmp_path / "file"
    file.write_text("")
    code, _, err = run_cli(["--home", str(file), "config", "smoke"], capsys)
    assert code == 2 and "is a file, not a folder" in err


@pytest.mark.slow
def test_the_homes_database_stays_inside_a_home_whose_name_looks_like_a_uri(tmp_path):
    from mlflow import MlflowClient

    from workbench.home import Home

    for name in ("x?mode=ro", "a%41b"):
        home = Home.resolve(tmp_path / name).create()
        MlflowClient(home.tracking_uri).search_experiments()
        assert (home.root / "mlflow.db").is_file(), name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a%41b", "x?mode=ro"]


@pytest.fixture
def not_mlflow():
    """An HTTP server that answers 404 to everything (a web page, not MLflow)."""
    import threading
    from http.server import BaseHTTPRequestHandler, HTTPServer

    class NotFound(BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_error(404)

        do_POST = do_GET

        def log_message(self, *args):
            pass

    server = HTTPServer(("127.0.0.1", 0), NotFound)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://u:Pw@127.0.0.1:{server.server_address[1]}"
    server.shutdown()


@pytest.mark.parametrize(
    ("uri", "message"),
    [
        ("http://u:Pw@[::1", "is malformed"),
        ("NOT_MLFLOW", "is no MLflow tracking server (HTTP 404 at /health)"),
        ("http://u:Pw@127.0.0.1:9", "cannot be reached"),
    ],
)
@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_a_bad_tracking_uri_is_one_line_within_seconds(
    uri, message, command, not_mlflow, tmp_path, capsys, monkeypatch
):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", not_mlflow if uri == "NOT_MLFLOW" else uri)
    home = ["--home", str(tmp_path / "h")]
    args = {
        "train": ["train", "--env", "FetchReach-v4", "--epochs", "1"],
        "evaluate": ["evaluate", "0" * 32],
    }[command]
    code, out, err = run_cli(home + args, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert message in err and "Pw" not in err + out


def test_redacted_hides_only_the_password():
    from workbench.redaction import redacted

    assert redacted("postgresql://bob:pw@db:5432/x") == "postgresql://bob:***@db:5432/x"
    assert redacted("sqlite:////tmp/h/mlflow.db") == "sqlite:////tmp/h/mlflow.db"
    assert redacted("http://host:5000/a@b") == "http://host:5000/a@b"


@pytest.mark.parametrize(
    ("text", "shown"),
    [
        ("postgresql://u@h:5432/db?password=Pw&x=1", "postgresql://u@h:5432/db?password=***&x=1"),
        ("postgresql:/u:Pw@host/db is not a database URL", "postgresql:/u:***@host/db is not"),
        ("postgresql://u:p@ss@host/db", "postgresql://u:***@host/db"),
        ("cannot reach 'http://u:p@[::1' (ValueError)", "'http://u:***@[::1' (ValueError)"),
        ("https://h/x?token=abc#top", "https://h/x?token=***#top"),
    ],
)
def test_no_password_survives_redaction_in_a_message(text, shown):
    from workbench.redaction import redacted

    assert shown in redacted(text)
    for secret in ("Pw", "p@ss", ":p@", "abc"):
        assert secret not in redacted(text).replace("u:***@", "")


def test_mlflow_prints_no_run_link_with_the_password():
    """MLflow's own "View run ... at: URL" (a tracking server's URL, user info and all) is
    switched off: the client returns before it asks the server anything or prints."""
    import io
    from contextlib import redirect_stdout

    from mlflow import MlflowClient
    from mlflow.environment_variables import MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT

    import workbench.tracking  # noqa: F401  (it switches the link off)

    assert MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT.get(), "MLflow's documented switch is on"
    client = MlflowClient("http://alice:S3cret-ML@127.0.0.1:9")
    printed = io.StringIO()
    with redirect_stdout(printed):  # where this MLflow prints the link (3.x's tracking client)
        client._tracking_client._log_url("0" * 32)
    assert printed.getvalue() == ""


def test_dashboard_refuses_an_address_it_cannot_listen_on(capsys):
    code, _, err = run_cli(["dashboard", "--host", "999.1.1.1"], capsys)
    assert code == 2 and "--host '999.1.1.1' is no address this machine can listen on" in err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b'a: &a ["x", "x"]\nb: &b [*a, *a]\nc: [*b, *b]\n', "YAML aliases (*a) are not allowed"),
        (b"\xff\xfe\x00garbage\xe9", "is not UTF-8 text"),
        (b"{x: " * 500 + b"1" + b"}" * 500, "nests deeper than 32 levels"),
        (b"tasks: [\n", "is not valid YAML"),
    ],
)
def test_hostile_profiles_get_one_line(content, message, tmp_path, capsys):
    profile = tmp_path / "p.yaml"
    profile.write_bytes(content)
    code, _, err = run_cli(["run-pipeline", str(profile), "--dry-run"], capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("depth", [40, 3000])  # past the cap; past what YAML's parser can
def test_an_override_nested_too_deep_gets_one_line(depth, capsys):
    override = "train=" + "[" * depth + "]" * depth
    code, _, err = run_cli(["run-pipeline", "smoke", override, "--dry-run"], capsys)
    assert code == 2 and "override of 'train' nests deeper than 32 levels" in err, err


def test_a_folder_named_as_a_profile_is_said_to_be_one(tmp_path, capsys):
    (tmp_path / "p.yaml").mkdir()
    code, _, err = run_cli(["run-pipeline", str(tmp_path / "p.yaml")], capsys)
    assert code == 2 and "is a folder, not a YAML file" in err


@pytest.mark.slow
def test_two_processes_opening_a_new_home_at_once_both_succeed(tmp_path):
    """MLflow's schema creation races on a new sqlite store; the home creates it under a lock."""
    import subprocess
    import sys

    code = (
        "import sys; from workbench.home import Home; from workbench.tracking import Tracker; "
        "home = Home.resolve(sys.argv[1]).create(); "
        "Tracker(home.tracking_uri, home.artifact_root).experiment('e')"
    )
    for attempt in range(2):
        home = tmp_path / f"home{attempt}"
        processes = [
            subprocess.Popen([sys.executable, "-c", code, str(home)], stderr=subprocess.PIPE)
            for _ in range(2)
        ]
        errors = [p.communicate(timeout=120)[1].decode() for p in processes]
        assert [p.returncode for p in processes] == [0, 0], errors


@pytest.mark.parametrize("name", ["../elsewhere", "/tmp/absolute", ".."])
def test_an_experiment_named_like_a_path_keeps_its_artifacts_in_the_home(name, tmp_path):
    from workbench.errors import WorkbenchInputError
    from workbench.home import Home
    from workbench.tracking import Tracker

    home = Home.resolve(tmp_path / "home").create()
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    if name == "..":
        with pytest.raises(WorkbenchInputError, match="is not allowed"):
            tracker.experiment(name)
        return
    experiment = tracker.client.get_experiment(tracker.experiment(name))
    location = experiment.artifact_location.removeprefix("file://")
    assert (
        location.startswith(str(home.artifacts) + "/")
        and "/" not in location[len(str(home.artifacts)) + 1 :]
    )


def test_a_new_home_is_private_and_an_unwritable_one_is_one_line(tmp_path, capsys):
    import stat

    from workbench.home import Home

    home = Home.resolve(tmp_path / "new" / "home").create()
    assert stat.S_IMODE(home.root.stat().st_mode) == 0o700
    # /proc refuses new folders to every user, root included (CI runs as root)
    code, _, err = run_cli(["--home", "/proc/1/workbench-home", "run-pipeline", "smoke"], capsys)
    assert code == 2 and "cannot be written" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate", "0123456789abcdef0123456789abcdef"], "no MLflow run"),
        (["report", "quick"], "holds no finished task runs"),
    ],
)
def test_failing_reads_create_no_database(args, message, tmp_path, capsys):
    home = tmp_path / "home"
    code, _, err = run_cli(["--home", str(home), *args], capsys)
    assert code == 2 and message in err
    assert not (home / "mlflow.db").exists()


KEYS = [
    "train.epochs", "train.ddpg.actor_lr", "train.ddpg.batch_size", "train.her.strategy",
    "lookahead.search.branching_factor", "lookahead.eps_end", "seeds", "methods", "tasks",
    "skills.collect.records", "macro.commit", "train", "experiment", "nonsense.key", "env_kwargs",
]  # fmt: skip
VALUES = [
    "0", "-1", "1e400", "inf", ".nan", "true", "null", "[]", "{}", "[0, 0]", "abc", "'5'",
    "{a: 1}", "[[[]]]", "1.5", "99999999999999999999", "\x00", "é", "*a", "&a 1", "[herlase]",
]  # fmt: skip


@given(
    overrides=st.lists(
        st.tuples(st.sampled_from(KEYS), st.sampled_from(VALUES) | st.text(max_size=8)),
        min_size=1,
        max_size=3,
    )
)
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_fuzzed_overrides_are_accepted_or_refused_in_one_line(overrides, tmp_path_factory, capsys):
    home = tmp_path_factory.mktemp("fuzz") / "home"
    texts = [f"{key}={value}" for key, value in overrides]
    code, out, err = run_cli(
        ["--home", str(home), "run-pipeline", "smoke", *texts, "--dry-run"], capsys
    )
    assert code in (0, 2), (texts, err)
    assert "Traceback" not in out + err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("workbench: error: ")
    assert not home.exists(), "a dry run or a refused config writes nothing"


PROFILE_KEYS = [
    "experiment", "tasks", "methods", "seeds", "skill_sets", "experiments", "timing", "report",
    "env_kwargs", "train", "lookahead", "param_noise", "macro", "skills", "epochs", "search",
    "ddpg", "her", "collect", "models", "branching_factor", "actor_lr", "batch_size",
]  # fmt: skip
SCALARS = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats()
    | st.text(max_size=8)
    | st.sampled_from(["workbench/PickAndMove-v0", "FetchReach-v4", "her", "herlase", "K3"])
    # a YAML timestamp, !!binary and !!set: types JSON cannot hold
    | st.sampled_from([datetime.date(2020, 1, 1), b"\x00\xff", {1, 2}])
)
KEY = st.sampled_from(PROFILE_KEYS) | st.text(max_size=6) | st.integers() | st.none()
SHAPES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(KEY, inner, max_size=4),
    max_leaves=12,
)
# where in a valid profile an edit puts a random shape
PATHS = [
    ("experiment",), ("tasks",), ("methods",), ("seeds",), ("skill_sets",), ("report",),
    ("train",), ("train", "epochs"), ("train", "ddpg"), ("train", "ddpg", "actor_lr"),
    ("lookahead",), ("lookahead", "search"), ("lookahead", "search", "branching_factor"),
    ("skills",), ("skills", "collect"), ("skills", "epochs", "grasp"), ("timing",),
    ("experiments",), ("experiments", "extra"), ("experiments", "extra", "tasks"),
    ("env_kwargs",), ("env_kwargs", "workbench/PickAndMove-v0"), ("macro",), ("nonsense",),
]  # fmt: skip
RAW_TEXTS = ["", "---\n", "~\n", "--- 1\n--- 2\n", "[]\n", "? [a, b]\n: c\n", "\t\n", "%TAG\n"]


def _edited_smoke(edits: list[tuple[tuple[str, ...], object]]) -> dict:
    """The smoke profile with each edit's value set at its key path (sections made on the way)."""
    document = yaml.safe_load(find_definition("smoke").read_text())
    for path, value in edits:
        node = document
        for part in path[:-1]:
            if not isinstance(node.get(part), dict):
                node[part] = {}
            node = node[part]
        node[path[-1]] = value
    return document


PROFILE_TEXTS = st.one_of(
    st.lists(st.tuples(st.sampled_from(PATHS), SHAPES), max_size=3).map(
        lambda edits: yaml.safe_dump(_edited_smoke(edits), sort_keys=False)
    ),
    st.dictionaries(KEY, SHAPES, max_size=5).map(lambda top: yaml.safe_dump(top, sort_keys=False)),
    SHAPES.map(lambda shape: yaml.safe_dump(shape, sort_keys=False)),
    st.sampled_from(RAW_TEXTS),
)


@given(text=PROFILE_TEXTS)
@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_fuzzed_profile_shapes_are_accepted_or_refused_in_one_line(text, tmp_path_factory, capsys):
    """Whole profiles of random YAML shapes (a top-level list or scalar, nested maps and lists,
    real keys with wrong types, dates and binary): a dry run or one line, and no home."""
    folder = tmp_path_factory.mktemp("shape")
    (folder / "profile.yaml").write_text(text, encoding="utf-8")
    home = folder / "home"
    code, out, err = run_cli(
        ["--home", str(home), "run-pipeline", str(folder / "profile.yaml"), "--dry-run"], capsys
    )
    assert code in (0, 2), (text, err)
    assert "Traceback" not in out + err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("workbench: error: "), err
    assert not home.exists(), "a dry run or a refused profile writes nothing"


def good_policy(folder):
    """A policy file of FetchReach-v4 (obs 10, goal 3, action 4), untrained."""
    from workbench.rl.config import TrainConfig
    from workbench.rl.ddpg import DDPGAgent
    from workbench.rl.policy_file import save_policy

    config = TrainConfig()
    agent = DDPGAgent(10, 3, 4, config.network, config.ddpg)
    checkpoint = {"agent": agent.state_dict(), "history": [0.0], "epoch": 1, "env_steps": 8}
    good = folder / "good.pt"
    save_policy(good, "FetchReach-v4", (10, 3, 4), config, checkpoint)
    return good


def crafted_policies(folder):
    """name -> (a crafted policy file, what its one-line refusal says)."""
    import copy
    import zipfile

    import torch

    payload = torch.load(good_policy(folder), weights_only=True)

    def variant(name, **changes):
        path = folder / f"{name}.pt"
        torch.save({**copy.deepcopy(payload), **changes}, path)
        return path

    files = {
        "list": (folder / "list.pt", "holds a list, not a mapping"),
        "scalar": (folder / "scalar.pt", "holds a Tensor, not a mapping"),
        "dims": (variant("dims", dims=[10, 3]), "are not three sizes"),
        "network": (variant("network", network={"hidden": "wide"}), "'hidden'"),
        "agent": (variant("agent", agent={}), "does not fit its dims"),
        "relabelled": (variant("relabelled", env="FetchPush-v4"), "a policy of another env"),
        "unknown env": (variant("env", env="FetchFly-v9"), "unknown env id"),
        "not zip": (folder / "text.pt", "no zip archive"),
        "bomb": (folder / "bomb.pt", "unpacks to"),
    }
    torch.save([1, 2], files["list"][0])
    torch.save(torch.tensor(3.0), files["scalar"][0])
    files["not zip"][0].write_text("hello")
    with zipfile.ZipFile(files["bomb"][0], "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("data.pkl", b"\0" * (300 << 20))  # 300 MiB of zeros: ~300 KB here
    return files


@pytest.mark.slow
def test_crafted_policy_files_are_refused_in_one_line(tmp_path, capsys):
    for name, (path, message) in crafted_policies(tmp_path).items():
        args = ["--home", str(tmp_path / "h"), "evaluate", str(path), "--episodes", "1"]
        code, _, err = run_cli(args, capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1, (name, err)
        assert message in err, (name, err)


LEAVES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 10**6),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.builds(lambda n: __import__("torch").zeros(n), st.integers(0, 4)),
)
VALUES = st.recursive(
    LEAVES,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)
PAYLOAD_KEYS = ("env", "dims", "network", "ddpg", "agent", "history", "epoch")


@given(
    changes=st.dictionaries(st.sampled_from(PAYLOAD_KEYS), VALUES, max_size=4),
    dropped=st.sets(st.sampled_from(PAYLOAD_KEYS), max_size=2),
)
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_fuzzed_policy_files_are_evaluated_or_refused_in_one_line(
    changes, dropped, tmp_path_factory, capsys
):
    """A real policy file with random keys replaced by random values (tensors, lists, maps,
    strings, numbers) or dropped: `evaluate` runs it or refuses it in one line, exit 2."""
    import torch

    folder = tmp_path_factory.mktemp("policy")
    payload = {**torch.load(good_policy(folder), weights_only=True), **changes}
    for key in dropped:
        payload.pop(key, None)
    torch.save(payload, folder / "fuzzed.pt")
    args = ["--home", str(folder / "h"), "evaluate", str(folder / "fuzzed.pt"), "--episodes", "1"]
    code, out, err = run_cli(args, capsys)
    assert code in (0, 2), (changes, dropped, err)
    assert "Traceback" not in out + err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("workbench: error: "), err


HOME_DATABASE_DAMAGES = {
    "random bytes": (
        lambda home: (home / "mlflow.db").write_bytes(b"\x8f" * 5000),
        "is not an SQLite database",
    ),
    "a folder": (lambda home: (home / "mlflow.db").mkdir(), "mlflow.db' is not a file"),
    "a folder as its lock": (
        lambda home: (home / "mlflow.db.lock").mkdir(),
        "mlflow.db.lock' is not a file",
    ),
}


@pytest.mark.parametrize("damage", list(HOME_DATABASE_DAMAGES))
def test_a_damaged_home_database_is_one_line_naming_it_and_the_fix(damage, tmp_path, capsys):
    home = tmp_path / "home"
    home.mkdir()
    make, message = HOME_DATABASE_DAMAGES[damage]
    make(home)
    tiny = ["--epochs", "1", "episodes_per_epoch=2", "cycles=1", "updates_per_cycle=1"]
    args = ["--home", str(home), "train", "--env", "FetchReach-v4", *tiny]
    code, _, err = run_cli(args, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert message in err and "move it aside" in err
    stages = home / "stages"
    assert not stages.exists() or not any(stages.iterdir()), "refused before any work"


TINY_TRAIN = ["--epochs", "1", "episodes_per_epoch=2", "cycles=1", "updates_per_cycle=1"]


@pytest.mark.slow
def test_a_home_database_locked_by_another_process_is_one_line_naming_it(tmp_path):
    """Another process inside a long write transaction on the home's database: one line that
    names the database and says another process holds it, no traceback, no stage started."""
    from workbench.home import Home
    from workbench.tracking import initialise_store

    home = tmp_path / "home"
    initialise_store(Home.resolve(home).tracking_uri)
    holder = subprocess.Popen(
        [sys.executable, "-c", LOCK_HOLDER, str(home / "mlflow.db")],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        done = subprocess.run(
            [sys.executable, "-m", "workbench", "--home", str(home), "train"]
            + ["--env", "FetchReach-v4", *TINY_TRAIN],
            capture_output=True,
            text=True,
        )
    finally:
        holder.kill()
    code, err = done.returncode, done.stderr
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "mlflow.db' cannot be opened" in err and "another process holds it" in err, err
    assert not any((home / "stages").glob("*")), "refused before any work"


LOCK_HOLDER = """
import sqlite3, sys, time
connection = sqlite3.connect(sys.argv[1], isolation_level=None)
connection.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
time.sleep(600)
"""


def _without_file_permission_override() -> list[str]:
    """The command prefix under which permissions stop this process: none for a user,
    ``setpriv`` without the capabilities that let root write anywhere for root."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: permissions cannot stop the workbench")
    caps = "-dac_override,-dac_read_search,-fowner"
    return ["setpriv", f"--inh-caps={caps}", f"--bounding-set={caps}"]


def _writable(folder: Path, writable: bool) -> None:
    """The owner's write permission on ``folder`` and everything under it, given or taken."""
    for path in [folder, *folder.rglob("*")]:
        mode = path.stat().st_mode
        path.chmod(mode | 0o200 if writable else mode & ~0o222)


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.slow
@pytest.mark.parametrize(
    "command",
    [
        ["train", "--env", "FetchReach-v4", *TINY_TRAIN],
        ["skills", "import", "paper"],
        ["run-pipeline", "smoke"],
    ],
    ids=["train", "skills import", "run-pipeline"],
)
def test_a_read_only_home_is_one_line_naming_the_path_and_left_as_it_was(command, tmp_path):
    home = tmp_path / "home"
    subprocess.run(
        [sys.executable, "-m", "workbench", "--home", str(home), "skills", "import", "paper"],
        check=True,
        capture_output=True,
    )
    before = _tree(home)
    _writable(home, False)
    try:
        done = subprocess.run(
            [*_without_file_permission_override(), sys.executable, "-m", "workbench"]
            + ["--home", str(home), *command],
            capture_output=True,
            text=True,
            cwd=tmp_path,
        )
    finally:
        _writable(home, True)
    said = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(said) == 1, done.stderr
    assert f"'{home}" in said[0] and ("cannot write" in said[0] or "cannot be opened" in said[0])
    assert "can be written" in said[0], said[0]
    assert _tree(home) == before, "nothing in the home changed"


@pytest.mark.parametrize("where", ["missing/episodes.csv", "."])
def test_an_episodes_csv_outside_a_folder_is_one_line_before_any_episode(where, tmp_path, capsys):
    target = tmp_path / where
    args = ["--home", str(tmp_path / "h"), "evaluate", str(good_policy(tmp_path))]
    code, _, err = run_cli([*args, "--episodes-csv", str(target)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"--episodes-csv '{target}' must be a file in an existing folder" in err
    assert not (tmp_path / "missing").exists() and not (tmp_path / "h" / "mlflow.db").exists()


def test_a_video_without_an_opengl_context_is_one_line_naming_the_backend(
    tmp_path, capsys, monkeypatch
):
    """GLFW without a display (what a bare MUJOCO_GL=glfw on a server gives): one line that
    names the backend, MuJoCo's cause and the fix, before any episode; no video folder."""
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    video = tmp_path / "videos"
    args = ["--home", str(tmp_path / "h"), "evaluate", str(good_policy(tmp_path))]
    code, _, err = run_cli([*args, "--episodes", "1", "--video", str(video)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "no OpenGL context under MUJOCO_GL glfw (" in err and "use MUJOCO_GL=egl" in err
    assert not video.exists()

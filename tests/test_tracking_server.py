"""A real tracking server: a password in the tracking URI's user info reaches no output and no
file of the home, however MLflow's client and the workbench report the run."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

pytestmark = pytest.mark.services

SECRET = "S3cret-ML-pw"
TINY = ["--epochs", "1", "episodes_per_epoch=2", "cycles=1", "updates_per_cycle=1"]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def tracking_server(tmp_path):
    """``mlflow server`` on a free local port, its store in ``tmp_path``; yields its URL."""
    port = free_port()
    log = (tmp_path / "server.log").open("w")
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mlflow",
            "server",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--backend-store-uri",
            f"sqlite:///{tmp_path / 'server.db'}",
            "--artifacts-destination",
            str(tmp_path / "server-artifacts"),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2):
                    break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    pytest.fail(
                        f"mlflow server did not start: {(tmp_path / 'server.log').read_text()}"
                    )
                time.sleep(0.5)
        yield url
    finally:
        server.terminate()
        server.wait(timeout=30)
        log.close()


def test_a_password_in_a_real_servers_uri_is_printed_nowhere_and_kept_nowhere(
    tracking_server, tmp_path
):
    from mlflow import MlflowClient

    home = tmp_path / "home"
    with_password = tracking_server.replace("http://", f"http://alice:{SECRET}@")
    env = {**os.environ, "MLFLOW_TRACKING_URI": with_password}
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "workbench",
            "--home",
            str(home),
            "train",
            "--env",
            "FetchReach-v4",
            *TINY,
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    output = result.stdout + result.stderr
    assert SECRET not in output, output
    assert home.is_dir()
    for path in home.rglob("*"):
        if path.is_file():
            assert SECRET.encode() not in path.read_bytes(), path
    # the run did reach the server: the test watched a real round trip
    client = MlflowClient(tracking_server)
    experiments = client.search_experiments()
    runs = client.search_runs([e.experiment_id for e in experiments])
    assert any(run.data.metrics.get("test/success_rate") is not None for run in runs)

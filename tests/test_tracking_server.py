"""A real tracking server: a password in the tracking URI's user info reaches no output and no
file of the home, however MLflow's client and the workbench report the run."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.mlflow_server import mlflow_server

pytestmark = pytest.mark.services

SECRET = "S3cret-ML-pw"
TINY = ["--epochs", "1", "episodes_per_epoch=2", "cycles=1", "updates_per_cycle=1"]


@pytest.fixture
def tracking_server(tmp_path):
    """``mlflow server`` on a free local port, its store in ``tmp_path``; yields its URL."""
    artifacts = ["--artifacts-destination", str(tmp_path / "server-artifacts")]
    with mlflow_server(
        f"sqlite:///{tmp_path / 'server.db'}", tmp_path / "server.log", *artifacts
    ) as url:
        yield url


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

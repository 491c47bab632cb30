"""MLflow's own UI, in headless Chromium, on a home's experiment: the page the CLI prints
(``tracking.ui_url``) opens on the runs table; the same experiment's page without its view
parameter opens in MLflow 3's GenAI view, which a fresh browser gets by default."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.dashboard_browser import headless_page, require_chromium
from workbench.home import Home
from workbench.tracking import Tracker, ui_url

pytestmark = [pytest.mark.slow, pytest.mark.services]
RUN_NAME = "her s0 PickAndMove"


def _text(page) -> str:
    """The page's text so far ("" before its body exists: a loaded machine is slow to it)."""
    expression = "document.body ? document.body.innerText : ''"
    return page.call("Runtime.evaluate", expression=expression)["result"].get("value", "")


def _page_text(url: str, profile: Path, until: str, seconds: float = 90) -> str:
    """The page's text once it holds ``until`` (or when ``seconds`` have passed)."""
    with headless_page(url, profile) as page:
        deadline = time.monotonic() + seconds
        text = ""
        while time.monotonic() < deadline:
            text = _text(page)
            if until in text:
                break
            time.sleep(0.5)
        return " ".join(text.split())


@pytest.fixture
def mlflow_server(tmp_path):
    """``mlflow server`` on a home holding one experiment with one finished run."""
    home = Home(tmp_path / "home").create()
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    experiment = tracker.experiment("quick")
    run = tracker.start_run(experiment, RUN_NAME, {"method": "her"})
    tracker.log_metrics(run, {"test/success_rate": 0.5}, 1)
    tracker.finish(run)
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    command = [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", home.tracking_uri]
    log = (tmp_path / "server.log").open("w")
    server = subprocess.Popen(
        [*command, "--host", "127.0.0.1", "--port", str(port), "--workers", "1"],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                urllib.request.urlopen(f"{base}/health", timeout=2)
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise AssertionError((tmp_path / "server.log").read_text()[-2000:]) from None
                time.sleep(0.5)
        yield base, experiment
    finally:
        server.terminate()
        server.wait(timeout=30)


def test_the_printed_mlflow_page_opens_on_the_runs_not_on_genai(mlflow_server, tmp_path):
    require_chromium()
    base, experiment = mlflow_server
    url = ui_url(experiment, base)
    assert url == f"{base}/#/experiments/{experiment}?workflowType=machine_learning"
    runs = _page_text(url, tmp_path / "runs-profile", "1 matching run")
    assert "1 matching run" in runs and "Runs" in runs, runs[:500]
    # without it, 10 s of the same experiment's page: MLflow's GenAI view, never the runs
    plain = _page_text(
        f"{base}/#/experiments/{experiment}", tmp_path / "plain", "1 matching run", 10
    )
    assert "matching run" not in plain and "Overview" in plain, plain[:500]

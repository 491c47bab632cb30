"""MLflow's own UI, in headless Chromium, on a home's experiment: the page the CLI prints
(``tracking.ui_url``) opens on the runs table; the same experiment's page without its view
parameter opens in MLflow 3's GenAI view, which a fresh browser gets by default."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests.dashboard_browser import headless_page, require_chromium
from tests.mlflow_server import mlflow_server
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
def served(tmp_path):
    """``mlflow server`` on a home holding one experiment with one finished run."""
    home = Home(tmp_path / "home").create()
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    experiment = tracker.experiment("quick")
    run = tracker.start_run(experiment, RUN_NAME, {"method": "her"})
    tracker.log_metrics(run, {"test/success_rate": 0.5}, 1)
    tracker.finish(run)
    with mlflow_server(home.tracking_uri, tmp_path / "server.log") as base:
        yield base, experiment


def test_the_printed_mlflow_page_opens_on_the_runs_not_on_genai(served, tmp_path):
    require_chromium()
    base, experiment = served
    url = ui_url(experiment, base)
    assert url == f"{base}/#/experiments/{experiment}?workflowType=machine_learning"
    runs = _page_text(url, tmp_path / "runs-profile", "1 matching run")
    assert "1 matching run" in runs and "Runs" in runs, runs[:500]
    # without it, the same experiment's page opens on MLflow's GenAI view, not on the runs
    plain = _page_text(f"{base}/#/experiments/{experiment}", tmp_path / "plain", "Overview")
    assert "matching run" not in plain and "Overview" in plain, plain[:500]

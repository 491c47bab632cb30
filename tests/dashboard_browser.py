"""Headless Chromium for the dashboard's end-to-end test: open a page, take screenshots through
the DevTools protocol (no browser-driver package needed: websockets comes with viser)."""

from __future__ import annotations

import base64
import json
import os
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from itertools import count
from pathlib import Path
from typing import Any

import pytest
from websockets.sync.client import ClientConnection, connect

CHROMIUM = Path("/usr/bin/chromium")
# Without the background-networking flags Chromium's own connections get in the way here.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-port=0",
    "--hide-scrollbars",
)


def require_chromium() -> None:
    """Skip the test where Chromium is missing, or fail it in CI, which installs it."""
    if not CHROMIUM.is_file():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing (apt-get install chromium)")
        pytest.skip(f"{CHROMIUM} is missing")


class Page:
    """One page's DevTools connection."""

    def __init__(self, connection: ClientConnection) -> None:
        self.connection = connection
        self.ids = count(1)

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        request = next(self.ids)
        self.connection.send(json.dumps({"id": request, "method": method, "params": params}))
        while True:
            reply = json.loads(self.connection.recv(timeout=60))
            if reply.get("id") == request:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def screenshot(self, path: Path) -> Path:
        """The page as PNG, without viser's notices (e.g. "software WebGL rendering")."""
        self.call(
            "Runtime.evaluate",
            expression="document.querySelectorAll('.mantine-Notification-closeButton')"
            ".forEach((button) => button.click())",
        )
        time.sleep(0.5)  # the notice slides out
        data = self.call("Page.captureScreenshot", format="png")["data"]
        path.write_bytes(base64.b64decode(data))
        return path


def _devtools_port(profile: Path, deadline: float) -> int:
    marker = profile / "DevToolsActivePort"
    while time.monotonic() < deadline:
        if marker.is_file() and marker.read_text().strip():
            return int(marker.read_text().split()[0])
        time.sleep(0.1)
    raise TimeoutError("Chromium did not open its DevTools port")


@contextmanager
def headless_page(
    url: str, profile: Path, size: tuple[int, int] = (1600, 1000), timeout: float = 60
) -> Iterator[Page]:
    """Chromium showing ``url`` with a fresh profile folder; closed on exit."""
    profile.mkdir(parents=True, exist_ok=True)
    if any(profile.iterdir()):
        raise ValueError(f"{profile} is not an empty folder (Chromium needs a fresh profile)")
    process = subprocess.Popen(
        [str(CHROMIUM), *FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}"]
        + [url],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        port = _devtools_port(profile, time.monotonic() + timeout)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as reply:
            targets = json.load(reply)
        target = next(t for t in targets if t["type"] == "page" and t["url"].startswith(url))
        with connect(target["webSocketDebuggerUrl"], max_size=None) as connection:
            page = Page(connection)
            page.call(
                "Emulation.setDeviceMetricsOverride",
                width=size[0],
                height=size[1],
                deviceScaleFactor=1,
                mobile=False,
            )
            yield page
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()

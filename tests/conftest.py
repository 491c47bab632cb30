from __future__ import annotations

import pytest

from workbench.home import Home


@pytest.fixture
def home(tmp_path) -> Home:
    return Home.resolve(tmp_path / "home")


def read_trace(path) -> list[str]:
    try:
        return path.read_text().splitlines()
    except FileNotFoundError:
        return []

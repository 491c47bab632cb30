from __future__ import annotations

import pytest

from workbench.cli import main
from workbench.home import Home


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    """Exit status, stdout and stderr of ``workbench ARGS``."""
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    captured = capsys.readouterr()
    return exit_info.value.code, captured.out, captured.err


@pytest.fixture
def home(tmp_path) -> Home:
    return Home.resolve(tmp_path / "home")


def read_trace(path) -> list[str]:
    try:
        return path.read_text().splitlines()
    except FileNotFoundError:
        return []

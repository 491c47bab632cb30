from __future__ import annotations

import pytest

from workbench.cli import main
from workbench.home import Home

# the skill library's stages at a budget of seconds (dotted overrides of a profile's skills)
TINY_LIBRARY = [
    "skills.epochs.transit=1",
    "skills.epochs.grasp=1",
    "skills.epochs.transfer=1",
    "skills.train.episodes_per_epoch=2",
    "skills.train.cycles=2",
    "skills.train.updates_per_cycle=2",
    "skills.train.eval_episodes=2",
    "skills.final_eval_episodes=2",
    "skills.collect.records=6",
    "skills.collect.n_envs=3",
    "skills.models.successor_hidden=[16]",
    "skills.models.success_hidden=[8]",
    "skills.models.max_epochs=2",
]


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

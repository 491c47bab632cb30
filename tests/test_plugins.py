"""A method and a task from a package of their own (``tests/plugin_example``), installed into a
temp dir and found through its ``workbench.plugins`` entry points: the CLI lists them, the
pipeline trains both through the stage cache, and the plug-in's section is checked as any other.
Registration's own refusals are checked in process."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.envs.tasks import PickAndMove
from workbench.errors import WorkbenchInputError
from workbench.methods import METHODS, register_method
from workbench.methods.herlase.config import LookaheadConfig
from workbench.methods.spec import Section, step_method
from workbench.rl.config import TrainConfig
from workbench.run_config import TaskRunConfig

PLUGIN = Path(__file__).parent / "plugin_example"
PROFILE = PLUGIN / "her-random.yaml"
TASK = "her_random_plugin/PickAndMoveHigh-v0"


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory) -> dict[str, str]:
    """The environment of a process that has the plug-in installed (pip, into a temp dir on
    its PYTHONPATH: its entry points are read from the dist-info pip writes there)."""
    root = tmp_path_factory.mktemp("plugin")
    source = shutil.copytree(PLUGIN, root / "source")  # the build writes beside its sources
    install = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation"]
    subprocess.run(
        [*install, "--no-index", "-q", "--target", str(root / "site"), str(source)],
        check=True,
        capture_output=True,
    )
    return {**os.environ, "PYTHONPATH": str(root / "site")}


def _workbench(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "workbench", *args], env=env, capture_output=True, text=True
    )


def test_the_cli_lists_the_plugins_method_and_section_and_checks_its_values(plugin_env):
    help_text = _workbench({**plugin_env, "COLUMNS": "250"}, "train", "--help").stdout
    assert "<her|her_paramnoise|pas|her_pas|herlase|her_random>" in help_text
    keys = _workbench(plugin_env, "config", str(PROFILE), "--keys").stdout
    assert "random_exploration.probability: float = 0.5  (default 0.3)" in keys
    assert f'tasks: list[str] = ["{TASK}"]' in keys
    bad = _workbench(plugin_env, "config", str(PROFILE), "random_exploration.probability=2")
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "workbench: error: invalid value for 'random_exploration.probability': 2 "
        "(input should be less than or equal to 1)"
    ]


def test_the_pipeline_trains_the_plugins_method_on_its_task_through_the_cache(plugin_env, tmp_path):
    home = str(tmp_path / "home")
    first = _workbench(plugin_env, "--home", home, "run-pipeline", str(PROFILE))
    assert first.returncode == 0, first.stderr
    for method in ("her", "her_random"):
        assert f"finished train/{TASK}/{method}/seed0" in first.stderr
    again = _workbench(plugin_env, "--home", home, "run-pipeline", str(PROFILE))
    assert again.returncode == 0, again.stderr
    for method in ("her", "her_random"):
        assert f"reused train/{TASK}/{method}/seed0  cached" in again.stderr
    assert "running train/" not in again.stderr


def test_without_the_plugin_its_method_and_task_are_unknown_in_one_line(tmp_path):
    run = _workbench(dict(os.environ), "config", str(PROFILE))
    assert run.returncode == 2
    assert "unknown env id" in run.stderr and TASK in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_a_method_is_refused_a_bad_name_a_taken_name_or_a_late_section():
    assert "lookahead" in TaskRunConfig.model_fields, "the run schema is built"
    spec = METHODS["her"]
    with pytest.raises(WorkbenchInputError, match="method name 'Her-2' must be lower-case"):
        register_method("Her-2", spec)
    with pytest.raises(WorkbenchInputError, match="method 'her' is registered already"):
        register_method("her", METHODS["herlase"])
    taken = step_method("x", spec.explorer, sections={"lookahead": Section(TrainConfig, "x")})
    with pytest.raises(WorkbenchInputError, match="section 'lookahead' is another method's"):
        register_method("her_taken", taken)
    late = step_method("x", spec.explorer, sections={"late": Section(LookaheadConfig, "x")})
    with pytest.raises(WorkbenchInputError, match="brings the section 'late' after the run"):
        register_method("her_late", late)
    assert not {"Her-2", "her_taken", "her_late"} & set(METHODS)


def test_a_task_is_refused_an_env_id_out_of_gymnasiums_form():
    from workbench.envs.registry import register_task

    class Nameless(PickAndMove):
        env_id = "PickAndMoveAgain"

    with pytest.raises(WorkbenchInputError, match="env_id 'PickAndMoveAgain' must be"):
        register_task(Nameless)

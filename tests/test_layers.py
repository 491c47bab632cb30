"""The dependency direction: the learner and what it stands on (rl, explore, search, models,
skills, envs) import nothing from the layers above (pipeline, study, bench, report, cli), not
even for type checking."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "workbench"
LOWER = ("rl", "explore", "search", "models", "skills", "envs")
UPPER = ("workbench.pipeline", "workbench.study", "workbench.bench", "workbench.report")
UPPER_MODULES = ("workbench.cli",)


def upward_imports() -> set[tuple[str, str]]:
    found = set()
    for package in LOWER:
        for path in sorted((PACKAGE / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module:
                    modules = [node.module]
                elif isinstance(node, ast.Import):
                    modules = [alias.name for alias in node.names]
                else:
                    continue
                for module in modules:
                    if module.startswith(UPPER) or module in UPPER_MODULES:
                        found.add((path.relative_to(PACKAGE).as_posix(), module))
    return found


def test_lower_layers_reach_up_nowhere():
    assert upward_imports() == set()


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The walk finds an upward import where one is written (the check itself can fail)."""
    package = tmp_path / "workbench"
    for layer in LOWER:
        (package / layer).mkdir(parents=True)
    (package / "rl" / "reaching.py").write_text("from workbench.pipeline.profile import X\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", package)
    assert upward_imports() == {("rl/reaching.py", "workbench.pipeline.profile")}

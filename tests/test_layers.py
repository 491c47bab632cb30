"""The dependency direction: the learner and what it stands on (rl, explore, search, models,
skills, envs) import nothing from the layers above (pipeline, study, bench, report, cli).
The imports that still reach up are listed, to be removed, never added to."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "workbench"
LOWER = ("rl", "explore", "search", "models", "skills", "envs")
UPPER = ("workbench.pipeline", "workbench.study", "workbench.bench", "workbench.report")
UPPER_MODULES = ("workbench.cli",)

STILL_REACHING_UP = {
    ("rl/pas.py", "workbench.pipeline.profile"),
    ("rl/policy_eval.py", "workbench.pipeline.artifacts"),
    ("rl/policy_eval.py", "workbench.pipeline.profile"),
    ("rl/trainer.py", "workbench.pipeline.profile"),
    ("explore/__init__.py", "workbench.pipeline.profile"),
    ("skills/report.py", "workbench.pipeline.artifacts"),
    ("skills/report.py", "workbench.pipeline.runner"),
    ("skills/report.py", "workbench.pipeline.skill_stages"),
    ("skills/report.py", "workbench.pipeline.stages"),
}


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


def test_lower_layers_reach_up_no_further_than_listed():
    found = upward_imports()
    assert not found - STILL_REACHING_UP, (
        f"new imports from an upper layer: {found - STILL_REACHING_UP}"
    )
    assert not STILL_REACHING_UP - found, f"gone, remove from the list: {STILL_REACHING_UP - found}"

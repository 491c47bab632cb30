"""The dependency direction.

The learner and what it stands on (rl, methods, search, models, skills, envs, the run schema)
import nothing from the layers above (pipeline, study, bench, report, cli), not even for type
checking. Among themselves they import one way, in ``LOWER_ORDER``: a package imports only the
packages before it, so they form no cycle, type-only imports (``if TYPE_CHECKING:``) counted:
the learner takes a ``RunSpec`` and a method's code a ``MethodRun``, not the run schema above
them. No lower module names code above it by a
``"module:attribute"`` string that an import check could not see. The pipeline imports nothing
of the benchmarks (which run profiles through it).
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "workbench"
LOWER = ("rl", "methods", "search", "models", "skills", "envs")
UPPER = ("workbench.pipeline", "workbench.study", "workbench.bench", "workbench.report")
UPPER_MODULES = ("workbench.cli",)
LOWER_ORDER = ("envs", "models", "rl", "skills", "search", "methods", "run_config")
"""The lower packages (and the run schema's module), each importing only those before it."""
ENTRY_POINT = re.compile(r"^workbench(\.\w+)+:\w+$")


def _imports(path: Path) -> list[str]:
    """Each import of a module in ``path``, type-only ones (``if TYPE_CHECKING:``) included."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.append(node.module)
        elif isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
    return found


def _files(unit: str) -> list[Path]:
    folder = PACKAGE / unit
    return sorted(folder.rglob("*.py")) if folder.is_dir() else [PACKAGE / f"{unit}.py"]


def upward_imports() -> set[tuple[str, str]]:
    found = set()
    for package in LOWER:
        for path in _files(package):
            for module in _imports(path):
                if module.startswith(UPPER) or module in UPPER_MODULES:
                    found.add((path.relative_to(PACKAGE).as_posix(), module))
    return found


def imports_against_the_order() -> set[tuple[str, str]]:
    """(file, module) of each import by a lower package of itself's peers at or after it in
    ``LOWER_ORDER``, type-only ones included."""
    found = set()
    for rank, unit in enumerate(LOWER_ORDER):
        later = LOWER_ORDER[rank + 1 :]
        for path in _files(unit):
            for module in _imports(path):
                parts = module.split(".")
                if parts[0] != "workbench" or len(parts) < 2 or parts[1] not in later:
                    continue
                found.add((path.relative_to(PACKAGE).as_posix(), module))
    return found


def upward_entry_points() -> set[tuple[str, str]]:
    """(file, string) of each ``"module:attribute"`` string in a lower package that names code
    at or after it in ``LOWER_ORDER``, or above (gymnasium's registration of the package's own
    env class is fine)."""
    found = set()
    for rank, unit in enumerate(LOWER_ORDER):
        later = LOWER_ORDER[rank + 1 :]
        for path in _files(unit):
            for node in ast.walk(ast.parse(path.read_text())):
                text = node.value if isinstance(node, ast.Constant) else None
                if not isinstance(text, str) or not ENTRY_POINT.match(text):
                    continue
                target = text.split(":")[0].split(".")[1]
                if target in later or text.startswith(UPPER) or target == "cli":
                    found.add((path.relative_to(PACKAGE).as_posix(), text))
    return found


def test_lower_layers_reach_up_nowhere():
    assert upward_imports() == set()


def pipeline_imports_of_bench() -> set[tuple[str, str]]:
    """(file, module) of each import of the benchmarks by the pipeline: the benchmarks run
    profiles, so the pipeline must not need them back."""
    return {
        (path.relative_to(PACKAGE).as_posix(), module)
        for path in _files("pipeline")
        for module in _imports(path)
        if module.startswith("workbench.bench")
    }


def test_the_pipeline_imports_nothing_of_the_benchmarks():
    assert pipeline_imports_of_bench() == set()


def test_the_lower_packages_import_one_way_so_form_no_cycle():
    assert imports_against_the_order() == set()


def test_no_lower_module_names_code_above_it_by_an_entry_point_string():
    assert upward_entry_points() == set()


def test_the_checks_see_what_they_look_for(tmp_path, monkeypatch):
    """Each walk finds what it forbids where it is written (the checks themselves can fail)."""
    package = tmp_path / "workbench"
    for layer in set(LOWER) | set(LOWER_ORDER) - {"run_config"}:
        (package / layer).mkdir(parents=True)
    (package / "run_config.py").write_text("")
    (package / "rl" / "reaching.py").write_text("from workbench.pipeline.profile import X\n")
    (package / "skills" / "cycle.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "from workbench.methods.her import SPECS\n"
        "if TYPE_CHECKING:\n"
        "    from workbench.run_config import TaskRunConfig\n"
        "    from workbench.methods.spec import MethodSpec\n"
    )
    (package / "search" / "named.py").write_text('TRAINER = "workbench.methods.pas:train_pas"\n')
    (package / "pipeline").mkdir()
    (package / "pipeline" / "timing.py").write_text("from workbench.bench.machine import X\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", package)
    assert upward_imports() == {("rl/reaching.py", "workbench.pipeline.profile")}
    assert imports_against_the_order() == {
        ("skills/cycle.py", "workbench.methods.her"),
        ("skills/cycle.py", "workbench.run_config"),
        ("skills/cycle.py", "workbench.methods.spec"),
    }
    assert upward_entry_points() == {("search/named.py", "workbench.methods.pas:train_pas")}
    assert pipeline_imports_of_bench() == {("pipeline/timing.py", "workbench.bench.machine")}

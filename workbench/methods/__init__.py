"""The methods a task run can train with: one folder per method, one registration each.

A method's folder holds its config section, its explorer or trainer, and its ``SPECS`` (one
``MethodSpec`` per method name it registers, e.g. ``pas/`` registers PAS and HER-PAS). This
module registers them into ``METHODS``, then loads the plug-ins' methods (``workbench.plugins``);
the run schema (``workbench.run_config``), the pipeline, the bench, ``evaluate`` and the report
read it. Adding a method is its folder and one ``register_method`` call, here or in a package
of one's own (docs/extending.md).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Protocol

from workbench.errors import WorkbenchInputError
from workbench.method_names import Method
from workbench.methods.spec import MethodRun, MethodSpec, Section
from workbench.plugins import load_plugins

if TYPE_CHECKING:
    from workbench.rl.epoch_loop import RunContext, TrainedRun
    from workbench.skills.loaded import SkillLibrary

METHODS: dict[str, MethodSpec] = {}
METHOD_NAME = re.compile(r"[a-z][a-z0-9_]*")
_schema_sections: set[str] | None = None
"""The sections the run schema was built with, once it is (``schema_sections``)."""


def register_method(name: str, spec: MethodSpec) -> None:
    """Add a method under ``name``: the pipeline, ``workbench train``, the report and the
    studies take it from then on. A method with a config section of its own registers before
    the run schema is built, which a plug-in's entry point does (docs/extending.md)."""
    if not METHOD_NAME.fullmatch(name):
        raise WorkbenchInputError(
            f"method name '{name}' must be lower-case letters, digits and '_', a letter first"
        )
    if name in METHODS and METHODS[name] != spec:
        raise WorkbenchInputError(f"method '{name}' is registered already")
    for section, owned in spec.sections.items():
        taken = next((s.sections[section] for s in METHODS.values() if section in s.sections), None)
        if taken is not None and taken.model is not owned.model:
            raise WorkbenchInputError(
                f"method '{name}': section '{section}' is another method's, with the model "
                f"{taken.model.__name__}; name the section otherwise"
            )
        if _schema_sections is not None and section not in _schema_sections:
            raise WorkbenchInputError(
                f"method '{name}' brings the section '{section}' after the run schema was "
                "built: register it through a 'workbench.plugins' entry point, or before "
                "importing workbench.run_config"
            )
    METHODS[name] = spec


def skill_methods() -> tuple[str, ...]:
    """The methods that explore or act with the skill library."""
    return tuple(name for name, spec in METHODS.items() if spec.uses_skills)


def sections() -> dict[str, Section]:
    """Every method-owned config section of a task run, by name, in registration order."""
    return {name: s for spec in METHODS.values() for name, s in spec.sections.items()}


def section_owners(section: str) -> tuple[str, ...]:
    """The methods whose runs keep ``section``."""
    return tuple(name for name, spec in METHODS.items() if section in spec.sections)


def schema_sections() -> dict[str, Section]:
    """``sections()``, for the run schema to be built from: later registrations may bring no
    new section."""
    global _schema_sections
    found = sections()
    _schema_sections = set(found)
    return found


class TaskRun(Protocol):
    """A task run as ``train`` takes it (``workbench.run_config.TaskRunConfig``)."""

    method: str

    def method_run(self, skills: SkillLibrary | None = None) -> MethodRun: ...


def train(run: TaskRun, ctx: RunContext, skills: SkillLibrary | None = None) -> TrainedRun:
    """Train ``run`` with its method; the skill-based methods explore or act with ``skills``."""
    return METHODS[run.method].train(run.method_run(skills), ctx)


def _register_builtins() -> None:
    from workbench.methods import her, her_paramnoise, herlase, pas

    for package in (her, her_paramnoise, pas, herlase):
        for name, spec in package.SPECS.items():
            register_method(name, spec)


_register_builtins()
load_plugins("method", METHODS.__contains__)

__all__ = [
    "METHODS",
    "Method",
    "MethodRun",
    "MethodSpec",
    "Section",
    "register_method",
    "section_owners",
    "sections",
    "skill_methods",
    "train",
]

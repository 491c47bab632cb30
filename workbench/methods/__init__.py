"""The methods a task run can train with: one folder per method, one registration each.

A method's folder holds its config section, its explorer or trainer, and its ``SPECS`` (one
``MethodSpec`` per method name it registers, e.g. ``pas/`` registers PAS and HER-PAS). This
module gathers them into ``METHODS``, which the run schema (``workbench.run_config``), the
pipeline, the bench, ``evaluate`` and the report read; adding a method is its folder, its line
below and its test (docs/architecture.md, "How to add a method").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from workbench.method_names import Method
from workbench.methods import her, her_paramnoise, herlase, pas
from workbench.methods.spec import MethodSpec

if TYPE_CHECKING:
    from workbench.rl.epoch_loop import RunContext, TrainedRun
    from workbench.run_config import TaskRunConfig
    from workbench.skills.loaded import SkillLibrary

METHODS: dict[str, MethodSpec] = {
    **her.SPECS,
    **her_paramnoise.SPECS,
    **pas.SPECS,
    **herlase.SPECS,
}

SKILL_METHODS = tuple(name for name, spec in METHODS.items() if spec.uses_skills)
SECTIONS = tuple(dict.fromkeys(s for spec in METHODS.values() for s in spec.sections))
"""Every method-owned config section of a task run."""


def train(run: TaskRunConfig, ctx: RunContext, skills: SkillLibrary | None = None) -> TrainedRun:
    """Train ``run`` with its method; the skill-based methods explore or act with ``skills``."""
    return METHODS[run.method].train(run, ctx, skills)


__all__ = ["METHODS", "SECTIONS", "SKILL_METHODS", "Method", "MethodSpec", "train"]

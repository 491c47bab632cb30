"""The methods a task run can train with, in one table.

The run schema (``workbench.run_config``), the explorers, the stages, the bench and the report
read ``METHODS``; adding a method is an entry here, its explorer (or trainer) and a test
(docs/architecture.md, "How to add a method").

The table names the code that runs a method by entry point (``"module:attribute"``, as
gymnasium registers envs): the table sits below that code, since the run schema reads it and
the trainers read the run schema, so it imports the code only when a run asks for it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from workbench.config import StrictModel
from workbench.explore.config import LookaheadConfig, ParamNoiseConfig
from workbench.rl.config import MacroConfig

STEP_TRAINER = "workbench.rl.trainer:train"


@dataclass(frozen=True)
class MethodSpec:
    """One method: how figures name it, what it needs and owns, and the code that runs it."""

    label: str
    uses_skills: bool
    """It explores or acts with the skill library (so it needs one of the paper's tasks)."""
    explorer: str | None
    """Entry point ``(run, envs, agent, rng, skills) -> Explorer`` for the step trainer."""
    trainer: str = STEP_TRAINER
    """Entry point ``(run, ctx, skills) -> TrainedRun`` that trains a run of the method."""
    sections: Mapping[str, type[StrictModel]] = field(default_factory=dict)
    """Config sections of a task run the method owns (dropped from other methods' runs), each
    with the model whose defaults fill it."""
    layer_norm: bool = False
    """It trains LayerNorm networks whatever ``train.network`` says."""


METHODS: dict[str, MethodSpec] = {
    "her": MethodSpec("HER", False, "workbench.explore.action_noise:explorer_for_run"),
    "her_paramnoise": MethodSpec(
        "HER + ParamNoise",
        False,
        "workbench.explore.param_noise:explorer_for_run",
        sections={"param_noise": ParamNoiseConfig},
        # Plappert et al.: the perturbation of a normalised layer stays meaningful
        layer_norm=True,
    ),
    "pas": MethodSpec(
        "PAS", True, None, "workbench.rl.pas:train_pas", sections={"macro": MacroConfig}
    ),
    "her_pas": MethodSpec(
        "HER-PAS", True, None, "workbench.rl.pas:train_pas", sections={"macro": MacroConfig}
    ),
    "herlase": MethodSpec(
        "HERLASE",
        True,
        "workbench.explore.lookahead:explorer_for_run",
        sections={"lookahead": LookaheadConfig},
    ),
}

Method = Literal["her", "her_paramnoise", "pas", "her_pas", "herlase"]
"""A method's name (``METHODS``' keys; a test keeps the two equal)."""

SKILL_METHODS = tuple(name for name, spec in METHODS.items() if spec.uses_skills)
SECTIONS = tuple(dict.fromkeys(s for spec in METHODS.values() for s in spec.sections))
"""Every method-owned config section of a task run."""


def load_entry_point(path: str) -> Callable[..., Any]:
    """The attribute ``path`` (``"module:attribute"``) names."""
    module, _, attribute = path.partition(":")
    return getattr(importlib.import_module(module), attribute)

"""What a method registers: its ``MethodSpec``; ``step_method`` makes the spec of a method that
is DDPG + HER driven by an explorer of its own."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from workbench.config import StrictModel
from workbench.rl.trainer import ActorTermsBuilder, ExplorerBuilder, StepTrainer

if TYPE_CHECKING:
    from workbench.rl.epoch_loop import RunContext, TrainedRun
    from workbench.run_config import TaskRunConfig
    from workbench.skills.loaded import SkillLibrary


@dataclass(frozen=True)
class Section:
    """A config section a method owns: the model whose defaults fill it, and what it is for
    (``config --keys`` and the schema's description say it)."""

    model: type[StrictModel]
    description: str


Trainer = Callable[["TaskRunConfig", "RunContext", "SkillLibrary | None"], "TrainedRun"]
"""``(run, ctx, skills) -> TrainedRun``: trains one run of a method."""


@dataclass(frozen=True)
class MethodSpec:
    """One method: how figures name it, what it needs and owns, and the code that trains it."""

    label: str
    uses_skills: bool
    """It explores or acts with the skill library (so it needs one of the paper's tasks)."""
    train: Trainer
    explorer: ExplorerBuilder | None = None
    """How the step trainer explores, for a method built on it (None: a trainer of its own)."""
    sections: Mapping[str, Section] = field(default_factory=dict)
    """Config sections of a task run the method owns (dropped from other methods' runs), by
    their key in the run and in a profile."""
    layer_norm: bool = False
    """It trains LayerNorm networks whatever ``train.network`` says."""
    chooses_skills: bool = False
    """Its policy's actions are choices of skill and sub-goal, not the env's (PAS): ``evaluate``
    plays it through the skills."""


def step_method(
    label: str,
    explorer: ExplorerBuilder,
    *,
    uses_skills: bool = False,
    sections: Mapping[str, Section] | None = None,
    layer_norm: bool = False,
    actor_terms: ActorTermsBuilder | None = None,
) -> MethodSpec:
    """The spec of a method that is DDPG + HER (``StepTrainer``) explored by ``explorer``,
    its actor's loss holding ``actor_terms``' term where the method adds one."""

    def train(
        run: TaskRunConfig, ctx: RunContext, skills: SkillLibrary | None = None
    ) -> TrainedRun:
        return StepTrainer(run, ctx, explorer, skills, actor_terms).learn()

    return MethodSpec(label, uses_skills, train, explorer, dict(sections or {}), layer_norm)

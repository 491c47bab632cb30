"""What a method registers: its ``MethodSpec``; ``step_method`` makes the spec of a method that
is DDPG + HER driven by an explorer of its own. A method's code gets a ``MethodRun``: the
learner's spec of the run and the method's own parts, not the run schema above it."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from workbench.config import StrictModel
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.explorer import Explorer
from workbench.rl.her_buffer import HerReplayBuffer
from workbench.rl.run_spec import RunSpec
from workbench.rl.trainer import ActorTerms, StepTrainer
from workbench.rl.vec_env import LockstepGoalEnvs

if TYPE_CHECKING:
    from workbench.rl.epoch_loop import RunContext, TrainedRun
    from workbench.skills.loaded import SkillLibrary

SectionT = TypeVar("SectionT", bound=StrictModel)


@dataclass(frozen=True)
class Section:
    """A config section a method owns: the model whose defaults fill it, and what it is for
    (``config --keys`` and the schema's description say it)."""

    model: type[StrictModel]
    description: str


@dataclass(frozen=True)
class MethodRun:
    """One task run as its method's code sees it (``TaskRunConfig.method_run`` makes it)."""

    method: str
    spec: RunSpec
    """what the learner's frame trains: env, seed, the train section"""
    sections: Mapping[str, StrictModel] = field(default_factory=dict)
    """the method's own config sections, by key"""
    skill_set: str | None = None
    skills: SkillLibrary | None = None
    """the fitted library a skill-based method explores or acts with"""

    def section(self, model: type[SectionT]) -> SectionT:
        """The method's section of type ``model``, whatever key it is registered under."""
        for value in self.sections.values():
            if type(value) is model:
                return value
        raise LookupError(f"a {self.method} run has no section of type {model.__name__}")

    def skill_library(self) -> tuple[SkillLibrary, str]:
        """The library and the skill set of a skill-based method's run; a one-line error
        where the run has no fitted library."""
        if self.skills is None or self.skill_set is None:
            raise ValueError(f"method '{self.method}' needs a fitted skill library")
        return self.skills, self.skill_set


ExplorerBuilder = Callable[[MethodRun, LockstepGoalEnvs, DDPGAgent, np.random.Generator], Explorer]
"""``(run, envs, agent, rng) -> Explorer``: a method's explorer of a run."""
ActorTermsBuilder = Callable[[MethodRun, HerReplayBuffer], ActorTerms | None]
"""``(run, buffer) -> ActorTerms | None``: a method's actor terms for a run, if it adds any."""
Trainer = Callable[[MethodRun, "RunContext"], "TrainedRun"]
"""``(run, ctx) -> TrainedRun``: trains one run of a method."""
PolicyEvaluator = Callable[
    [
        MethodRun,
        dict,
        LockstepGoalEnvs,
        int,
        "list[dict[str, np.ndarray]] | None",
        "np.ndarray | None",
    ],
    tuple[DDPGAgent, float],
]
"""``(run, policy file payload, envs, episodes, seen, starts) -> (agent, success)``: how
``workbench evaluate`` plays a method's policy whose actions are not the env's (``seen`` and
``starts`` as ``rl.trainer.evaluate`` takes them)."""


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
    evaluate: PolicyEvaluator | None = None
    """How ``workbench evaluate`` plays its policy, where the policy's actions are not the
    env's (PAS chooses skills and sub-goals); None: as a plain action policy."""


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

    def train(run: MethodRun, ctx: RunContext) -> TrainedRun:
        terms = None if actor_terms is None else partial(actor_terms, run)
        return StepTrainer(run.spec, ctx, partial(explorer, run), terms).learn()

    return MethodSpec(label, uses_skills, train, explorer, dict(sections or {}), layer_norm)

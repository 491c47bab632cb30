"""Exploration strategies behind one interface (see ``base.Explorer``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from workbench.explore.action_noise import ActionNoiseExplorer
from workbench.explore.base import Explorer, Policy
from workbench.explore.lookahead import LookaheadExplorer, task_success_test
from workbench.explore.param_noise import ParamNoiseExplorer
from workbench.search.lookahead import LookaheadSearch

if TYPE_CHECKING:
    from workbench.pipeline.profile import TaskRunConfig
    from workbench.rl.ddpg import DDPGAgent
    from workbench.rl.vec_env import LockstepGoalEnvs
    from workbench.skills.loaded import SkillLibrary

SKILL_METHODS = ("herlase", "pas", "her_pas")
"""Methods that use the skill library (PAS and HER-PAS act through it, see workbench.rl.pas)."""


def make_explorer(
    run: TaskRunConfig,
    envs: LockstepGoalEnvs,
    agent: DDPGAgent,
    rng: np.random.Generator,
    skills: SkillLibrary | None = None,
) -> Explorer:
    """The explorer of a run's method (the methods' names are those of the pipeline config);
    the skill-based methods explore with the run's skill set of ``skills``."""
    noise = ActionNoiseExplorer(run.train.noise, envs.action_dim, rng)
    if run.method == "her":
        return noise
    if run.method == "her_paramnoise":
        generator = torch.Generator().manual_seed(run.seed)
        return ParamNoiseExplorer(agent, run.param_noise, envs.action_dim, rng, generator)
    if run.method in SKILL_METHODS and skills is None:
        raise ValueError(f"method '{run.method}' needs a fitted skill library")
    if run.method == "herlase":
        chosen, models = skills.select(run.skill_set)
        search = LookaheadSearch(
            chosen, models, run.lookahead.search, torch.Generator().manual_seed(run.seed)
        )
        return LookaheadExplorer(
            search,
            run.lookahead,
            noise,
            task_success_test(envs.compute_reward, envs.info_keys),
            rng,
            run.train.episodes_per_epoch,
        )
    raise ValueError(f"method '{run.method}' has no explorer")


__all__ = [
    "SKILL_METHODS",
    "ActionNoiseExplorer",
    "Explorer",
    "LookaheadExplorer",
    "ParamNoiseExplorer",
    "Policy",
    "make_explorer",
]

"""The explorer of a task run, by the builder ``workbench.methods.METHODS`` names for its method."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from workbench.explore.base import Explorer
from workbench.methods import METHODS, load_entry_point

if TYPE_CHECKING:
    from workbench.rl.ddpg import DDPGAgent
    from workbench.rl.vec_env import LockstepGoalEnvs
    from workbench.run_config import TaskRunConfig
    from workbench.skills.loaded import SkillLibrary


def make_explorer(
    run: TaskRunConfig,
    envs: LockstepGoalEnvs,
    agent: DDPGAgent,
    rng: np.random.Generator,
    skills: SkillLibrary | None = None,
) -> Explorer:
    """The explorer of a run's method, by the builder ``METHODS`` names for it; the
    skill-based methods explore with the run's skill set of ``skills``."""
    builder = METHODS[run.method].explorer
    if builder is None:
        raise ValueError(f"method '{run.method}' trains without the step trainer's explorers")
    return load_entry_point(builder)(run, envs, agent, rng, skills)

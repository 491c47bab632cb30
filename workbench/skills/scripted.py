"""Oracle skills: each acts with the scripted controller of its scene
(``workbench.envs.scripted``) instead of a trained policy, so that a meta-level learner (PAS,
HER-PAS) can be tested and benchmarked (``workbench bench pas``) without training skills first,
and with skills that do not fail."""

from __future__ import annotations

import numpy as np

from workbench.envs.scripted import ScriptedController, move_towards, transfer_controller
from workbench.models.skill_model import SkillModel, SkillModelConfig
from workbench.skills.library import SKILLS
from workbench.skills.loaded import SkillLibrary
from workbench.skills.skill import Skill, hold_gripper


class ScriptedSkill(Skill):
    """A skill whose actions are its scene's scripted controller's towards the sub-goal."""

    def __init__(self, name: str) -> None:  # no agent: acting is all an oracle does
        self.spec = SKILLS[name]

    def act(self, task_obs: np.ndarray, subgoals: np.ndarray) -> np.ndarray:
        return np.stack(
            [self._act(obs, goal) for obs, goal in zip(task_obs, subgoals, strict=True)]
        )

    def _act(self, obs: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        grip = hold_gripper(obs)
        if self.name == "transit":
            return move_towards(obs[0:3], subgoal, float(grip))
        observation = {"observation": obs, "desired_goal": subgoal}
        if self.name == "grasp":
            return ScriptedController()(observation)
        return np.array([*transfer_controller(observation), grip], dtype=np.float32)


def scripted_library() -> SkillLibrary:
    """The three skills as oracles; their models are untrained (PAS does not use them)."""
    small = SkillModelConfig(successor_hidden=[8], success_hidden=[8])
    return SkillLibrary(
        {name: ScriptedSkill(name) for name in SKILLS},
        {name: SkillModel(25, 3, small) for name in SKILLS},
    )

"""A fitted skill library as the look-ahead search uses it: skills with their T and u."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from workbench.models.skill_model import MODEL_FILE, SkillModel, load_skill_model
from workbench.rl.policy_file import POLICY_FILE
from workbench.skills.library import SKILL_SETS
from workbench.skills.skill import Skill


@dataclass
class SkillLibrary:
    skills: dict[str, Skill]
    models: dict[str, SkillModel]

    def select(self, skill_set: str) -> tuple[list[Skill], list[SkillModel]]:
        """The skills of a skill set (K1, K2, K3) and their models, in the set's order."""
        names = SKILL_SETS[skill_set]
        return [self.skills[n] for n in names], [self.models[n] for n in names]

    @classmethod
    def from_stage_outputs(cls, inputs: Mapping[str, Path]) -> SkillLibrary:
        """From the output folders of the library's stages (``skills/<name>/train`` and
        ``skills/<name>/fit``)."""
        skills, models = {}, {}
        for stage, folder in inputs.items():
            parts = stage.split("/")
            if len(parts) != 3 or parts[0] != "skills":
                continue
            if parts[2] == "train":
                skills[parts[1]] = Skill.load(parts[1], folder / POLICY_FILE)
            elif parts[2] == "fit":
                name, model = load_skill_model(folder / MODEL_FILE)
                models[name] = model
        return cls(skills, models)

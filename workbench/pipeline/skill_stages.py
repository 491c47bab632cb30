"""The skill library's stages: per skill, train -> collect outcomes -> fit T and u.

Every skill's collection needs all three trained skills (the others start its records from
states they reach); its fit needs its collection. The library does not depend on a task or a
skill set, so every task run of every method shares one library.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from workbench.config import Seed, StrictModel
from workbench.models.skill_model import SkillModelConfig
from workbench.pipeline.stage import Stage
from workbench.pipeline.stages import collect_skill, fit_skill, train_skill
from workbench.rl.config import TrainConfig
from workbench.skills.collect import CollectConfig
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import SKILLS

SkillName = Literal["transit", "grasp", "transfer"]


class SkillTrainRun(StrictModel):
    skill: SkillName
    seed: Seed
    train: TrainConfig
    final_eval_episodes: int = Field(ge=1)


class SkillCollectRun(StrictModel):
    skill: SkillName
    seed: Seed
    collect: CollectConfig


class SkillFitRun(StrictModel):
    skill: SkillName
    seed: Seed
    models: SkillModelConfig


STEPS = ("train", "collect", "fit")
SKILL_STAGE_CONFIGS: dict[str, type[StrictModel]] = {
    "skill.train": SkillTrainRun,
    "skill.collect": SkillCollectRun,
    "skill.fit": SkillFitRun,
}
"""The library's stage kinds and the config model of each."""


def skill_stage_name(skill: str, step: str) -> str:
    return f"skills/{skill}/{step}"


def skill_stages(config: SkillLibraryConfig, until: str = "fit") -> list[Stage]:
    """The library's stages up to and including step ``until`` (train, collect or fit)."""
    steps = STEPS[: STEPS.index(until) + 1]
    stages: list[Stage] = []
    for skill in SKILLS:
        tags = {"skill": skill}
        train = config.train.model_copy(update={"epochs": getattr(config.epochs, skill)})
        stages.append(
            Stage(
                name=skill_stage_name(skill, "train"),
                kind="skill.train",
                run=train_skill,
                config=SkillTrainRun(
                    skill=skill,
                    seed=config.seed,
                    train=train,
                    final_eval_episodes=config.final_eval_episodes,
                ),
                tags={**tags, "task": SKILLS[skill].env_id, "method": "her"},
            )
        )
        if "collect" in steps:
            stages.append(
                Stage(
                    name=skill_stage_name(skill, "collect"),
                    kind="skill.collect",
                    run=collect_skill,
                    config=SkillCollectRun(skill=skill, seed=config.seed, collect=config.collect),
                    needs=tuple(skill_stage_name(s, "train") for s in SKILLS),
                    tags=tags,
                )
            )
        if "fit" in steps:
            stages.append(
                Stage(
                    name=skill_stage_name(skill, "fit"),
                    kind="skill.fit",
                    run=fit_skill,
                    config=SkillFitRun(skill=skill, seed=config.seed, models=config.models),
                    needs=(skill_stage_name(skill, "collect"),),
                    tags=tags,
                )
            )
    return stages

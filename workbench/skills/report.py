"""The skill library's scores, read from a home's finished stages."""

from __future__ import annotations

from typing import Any

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder, read_json
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.pipeline.skill_stages import skill_stage_name, skill_stages
from workbench.pipeline.stages import MODEL_METRICS
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import SKILLS
from workbench.skills.loaded import SkillLibrary


def finished_library(home: Home, config: SkillLibraryConfig) -> dict[str, StageFolder]:
    """The cache folders of the library's stages for ``config``, all of them finished."""
    identities = stage_identities(stage_order(skill_stages(config)))
    folders = {name: StageFolder(home.stages, identity) for name, identity in identities.items()}
    missing = [name for name, folder in folders.items() if not folder.is_finished()]
    if missing:
        raise WorkbenchInputError(
            f"skill stages not finished for this config: {', '.join(missing)}; "
            "run 'workbench skills fit' with the same profile and overrides first"
        )
    return folders


def load_library(home: Home, config: SkillLibraryConfig) -> SkillLibrary:
    folders = finished_library(home, config)
    return SkillLibrary.from_stage_outputs({name: f.final for name, f in folders.items()})


def skills_report(home: Home, config: SkillLibraryConfig) -> dict[str, Any]:
    """Per skill: its final test success and its models' held-out metrics."""
    folders = finished_library(home, config)
    skills: dict[str, dict[str, Any]] = {}
    for skill in SKILLS:
        trained = folders[skill_stage_name(skill, "train")].manifest().get("metrics", {})
        fitted = read_json(folders[skill_stage_name(skill, "fit")].final / MODEL_METRICS)
        collected = folders[skill_stage_name(skill, "collect")].manifest().get("metrics", {})
        skills[skill] = {
            "test_success": trained.get("final/test_success_eval"),
            "eval_episodes": trained.get("final/eval_episodes"),
            "records": collected.get("collect/records"),
            "records_success_fraction": collected.get("collect/success_fraction"),
            **{k: v for k, v in fitted.items() if k != "skill"},
        }
    return {"skills": skills}

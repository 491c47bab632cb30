"""The skill library's scores, read from a home's finished stages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.models.fit import score, split_indices
from workbench.models.skill_model import MODEL_FILE, load_skill_model
from workbench.pipeline.artifacts import StageFolder, read_json
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.pipeline.skill_stages import skill_stage_name, skill_stages
from workbench.pipeline.stages import MODEL_METRICS, RECORDS_FILE
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import SKILLS
from workbench.skills.loaded import SkillLibrary


def finished_library(home: Home, config: SkillLibraryConfig) -> dict[str, StageFolder]:
    """The cache folders of the library's stages for ``config``: every train and fit stage
    finished (the collect stages may be absent, as after ``workbench skills import``)."""
    identities = stage_identities(stage_order(skill_stages(config)))
    folders = {name: StageFolder(home.stages, identity) for name, identity in identities.items()}
    missing = [
        name
        for name, folder in folders.items()
        if not folder.is_finished() and not name.endswith("/collect")
    ]
    if missing:
        raise WorkbenchInputError(
            f"skill stages not finished for this config: {', '.join(missing)}; "
            "run 'workbench skills fit' with the same profile and overrides first"
        )
    return folders


def load_library(home: Home, config: SkillLibraryConfig) -> SkillLibrary:
    folders = finished_library(home, config)
    return SkillLibrary.from_stage_outputs({name: f.final for name, f in folders.items()})


def held_out_scores(records_folder: Path, model_folder: Path, config: SkillLibraryConfig) -> dict:
    """The fitted model scored on its test split now (the fit stage's ``metrics.json`` holds
    the scores of the code that fitted it)."""
    with np.load(records_folder / RECORDS_FILE) as data:
        records = {key: data[key] for key in data.files}
    _, model = load_skill_model(model_folder / MODEL_FILE)
    splits = split_indices(len(records["success"]), config.models, config.seed)
    epochs = {k: v for k, v in read_json(model_folder / MODEL_METRICS).items() if "epochs" in k}
    return {**score(model, records, splits), **epochs}


def skills_report(home: Home, config: SkillLibraryConfig) -> dict[str, Any]:
    """Per skill: its final test success and its models' held-out metrics."""
    folders = finished_library(home, config)
    skills: dict[str, dict[str, Any]] = {}
    for skill in SKILLS:
        trained = folders[skill_stage_name(skill, "train")].manifest().get("metrics", {})
        collect, fit = (
            folders[skill_stage_name(skill, "collect")],
            folders[skill_stage_name(skill, "fit")],
        )
        if collect.is_finished():
            fitted = held_out_scores(collect.final, fit.final, config)
            collected = collect.manifest().get("metrics", {})
        else:  # records not kept: the scores the fit stage wrote when it ran
            fitted, collected = read_json(fit.final / MODEL_METRICS), {}
        skills[skill] = {
            "test_success": trained.get("final/test_success_eval"),
            "eval_episodes": trained.get("final/eval_episodes"),
            "records": collected.get("collect/records"),
            "records_success_fraction": collected.get("collect/success_fraction"),
            **{k: v for k, v in fitted.items() if k != "skill"},
        }
    return {"skills": skills}

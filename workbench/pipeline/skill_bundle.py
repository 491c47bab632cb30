"""A profile's skill library as a bundle: exported from one home, imported into another.

The bundle holds the stages a task run reads, each skill's ``train`` (its policy and scores)
and ``fit`` (T and u with their held-out metrics), with their manifests and configs; with
``with_records`` also each skill's ``collect`` (its outcome records), so that T and u can be
refitted under other settings without collecting again. At ``float16`` the skill models' weight
matrices are stored at half precision; the export then plans with both libraries from the same
states and records whether the search's choices changed (``bundle.json``, ``precision_check``).

The paper profile's library ships with the workbench (``pipelines/skills/paper.tar.gz``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from workbench.config import definitions_dir
from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.models.skill_model import MODEL_FILE, write_half_precision
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.bundle import (
    BUNDLE_SUFFIX,
    MAX_UNPACKED_BYTES,
    ImportedStage,
    check_bundle_path,
    import_bundle,
    read_index,
    stage_folder_copy,
    write_bundle,
)
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.pipeline.skill_stages import SKILL_STAGE_CONFIGS, skill_stages
from workbench.search.agreement import search_agreement
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.loaded import SkillLibrary

PRECISIONS = ("float32", "float16")
SHIPPED_FOLDER = "skills"


def shipped_bundles() -> dict[str, Path]:
    """Name -> path of the bundles that ship with the workbench."""
    folder = definitions_dir("pipelines") / SHIPPED_FOLDER
    return {p.name.removesuffix(BUNDLE_SUFFIX): p for p in sorted(folder.glob(f"*{BUNDLE_SUFFIX}"))}


def find_bundle(name: str) -> Path:
    """A shipped bundle by name (``paper``), else a path."""
    shipped = shipped_bundles()
    if name in shipped:
        return shipped[name]
    path = Path(name)
    if not path.name.endswith(BUNDLE_SUFFIX):
        raise WorkbenchInputError(
            f"unknown skill library '{name}'; shipped: {', '.join(shipped) or 'none'} "
            f"(or a path to a {BUNDLE_SUFFIX} bundle)"
        )
    return path


def library_stage_identities(config: SkillLibraryConfig, with_records: bool) -> dict[str, str]:
    identities = stage_identities(stage_order(skill_stages(config)))
    steps = ("train", "collect", "fit") if with_records else ("train", "fit")
    return {name: identity for name, identity in identities.items() if name.split("/")[2] in steps}


def export_library(
    home: Home,
    config: SkillLibraryConfig,
    path: Path,
    precision: str = "float32",
    with_records: bool = False,
    plans: int = 200,
) -> dict[str, Any]:
    """Write the bundle of ``config``'s finished library in ``home`` to ``path``; returns
    what ``bundle.json`` says beside its file list."""
    if precision not in PRECISIONS:
        raise WorkbenchInputError(f"precision '{precision}' is not one of {', '.join(PRECISIONS)}")
    check_bundle_path(path)
    identities = library_stage_identities(config, with_records)
    missing = [n for n, i in identities.items() if not StageFolder(home.stages, i).is_finished()]
    if missing:
        raise WorkbenchInputError(
            f"skill stages not finished in {home.root}: {', '.join(missing)}; run "
            "'workbench skills fit' with the same profile and overrides first (with "
            "--with-records, the collect stages must be kept too)"
        )
    about: dict[str, Any] = {
        "library_config": config.model_dump(mode="json"),
        "precision": precision,
    }

    def halve(source: Path, target: Path) -> bool:
        if precision == "float16" and source.name == MODEL_FILE:
            write_half_precision(source, target)
            return True
        return False

    with tempfile.TemporaryDirectory() as scratch:
        staged = Path(scratch)
        for identity in identities.values():
            stage_folder_copy(home.stages / identity, staged / identity, halve)
        if precision == "float16":
            about["precision_check"] = search_agreement(
                _library(home.stages, identities), _library(staged, identities), plans
            )
        write_bundle(staged, identities, path, about)
    return about


def _library(root: Path, identities: dict[str, str]) -> SkillLibrary:
    return SkillLibrary.from_stage_outputs({name: root / i for name, i in identities.items()})


def import_library(
    home: Home, name: str, max_bytes: int = MAX_UNPACKED_BYTES
) -> list[ImportedStage]:
    """Import a shipped or saved bundle; a bad one is refused before the home is touched."""
    path = find_bundle(name)
    read_index(path)
    return import_bundle(path, home.create().stages, SKILL_STAGE_CONFIGS, max_bytes)

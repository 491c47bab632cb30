"""The shipped profiles: the authors-code profile equals the table of the code's values
(docs/authors-code-values.yaml), key by key, and so does docs/fidelity.md's table of it; every
profile resolves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from workbench.config import available_definitions, load_config
from workbench.pipeline.profile import PipelineConfig, build_stages
from workbench.pipeline.runner import stage_identities, stage_order

DOCS = Path(__file__).resolve().parent.parent / "docs"
FIDELITY = DOCS / "fidelity.md"
SECTION = "## The authors' code as a profile"
CODE_VALUES = DOCS / "authors-code-values.yaml"


def code_values() -> dict[str, object]:
    """Key -> the authors' code's value, from CODE_VALUES."""
    return {key: row["value"] for key, row in yaml.safe_load(CODE_VALUES.read_text()).items()}


def fidelity_table() -> dict[str, object]:
    """Key -> value of the table under SECTION in docs/fidelity.md."""
    text = FIDELITY.read_text()
    section = text[text.index(SECTION) :].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        match = re.fullmatch(r"\|[^|]+\|[^|]+\| `([^`]+)` \| ([^|]+) \|", line.strip())
        if match:
            rows[match.group(1)] = yaml.safe_load(match.group(2).strip())
    return rows


def resolved(config: dict, dotted: str) -> object:
    """``dotted`` looked up in a dumped config; env_kwargs keys hold the task id whole."""
    if dotted.startswith("env_kwargs."):
        task, key = dotted.removeprefix("env_kwargs.").rsplit(".", 1)
        return config["env_kwargs"][task][key]
    value = config
    for part in dotted.split("."):
        value = value[part]
    return value


def test_authors_code_profile_takes_the_codes_values():
    values = code_values()
    assert len(values) >= 30, "the table of the code's values lost rows"
    config = load_config(PipelineConfig, "authors-code").model_dump(mode="json")
    differing = {
        key: (resolved(config, key), value)
        for key, value in values.items()
        if resolved(config, key) != value
    }
    assert not differing, f"profile value != the code's value: {differing}"


def test_fidelitys_table_of_the_profile_says_the_codes_values():
    assert fidelity_table() == code_values()


@pytest.mark.parametrize("profile", available_definitions())
def test_every_shipped_profile_resolves(profile):
    assert load_config(PipelineConfig, profile).experiment


@pytest.mark.parametrize("profile", available_definitions())
def test_every_shipped_profile_narrows_to_each_of_its_tasks(profile):
    """``tasks=[TASK]`` on the command line works even where the profile's env_kwargs name
    another task (authors-code's Put A inside B threshold), and keeps TASK's own arguments."""
    full = load_config(PipelineConfig, profile)
    for task in full.tasks:
        narrowed = load_config(PipelineConfig, profile, [f"tasks=[{task}]"])
        assert narrowed.tasks == [task]
        run = narrowed.task_run(task, narrowed.methods[0])
        assert run.env_kwargs == full.env_kwargs.get(task, {})


def test_paper_small_reuses_every_run_it_shares_with_quick():
    """paper-small's comment promises it: same settings, so the same stage identities."""

    def identities(profile: str) -> dict[str, str]:
        stages = build_stages(load_config(PipelineConfig, profile))
        return stage_identities(stage_order(stages))

    quick, small = identities("quick"), identities("paper-small")
    shared = {name for name in quick if name.startswith("train/")} & set(small)
    assert len(shared) == 8, "HER and HERLASE-K1 on two tasks, two seeds"
    assert all(quick[name] == small[name] for name in shared)

"""Stage identities: stable across refactors and added keys, changed by what changes results.

``tests/data/identity_defaults.json`` pins every stage kind's schema and its config's
defaults at that schema. A default that changes under the same schema would leave every
cached result under an identity that no longer says how it was made: the test names the key
and asks for the schema bump. After a bump, rewrite the pin: ``python tests/test_identities.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import Field

from workbench.config import StrictModel, load_config
from workbench.pipeline.identity import config_defaults
from workbench.pipeline.profile import PipelineConfig, build_stages, task_run_stage
from workbench.pipeline.stage import Stage
from workbench.run_config import TaskRunConfig

PIN = Path(__file__).parent / "data" / "identity_defaults.json"


def stage_kinds() -> dict[str, dict]:
    """Every stage kind the paper profile builds, with its schema and its config's defaults."""
    kinds: dict[str, dict] = {}
    for stage in build_stages(load_config(PipelineConfig, "paper")):
        kinds.setdefault(
            stage.kind, {"schema": stage.schema, "defaults": config_defaults(type(stage.config))}
        )
    return kinds


def test_no_default_changes_under_a_pinned_schema():
    pinned = json.loads(PIN.read_text())
    current = stage_kinds()
    assert set(current) == set(pinned), "a stage kind came or went: rewrite the pin"
    for kind, now in current.items():
        then = pinned[kind]
        assert now["schema"] >= then["schema"], f"{kind}'s schema went back"
        if now["schema"] > then["schema"]:
            continue  # the bump's pin is rewritten with it
        changed = {
            key: (value, now["defaults"][key])
            for key, value in then["defaults"].items()
            if key in now["defaults"] and now["defaults"][key] != value
        }
        assert not changed, (
            f"defaults of stage kind '{kind}' changed under schema {then['schema']}: "
            f"{changed}; bump its schema, then rewrite the pin"
        )


class Before(StrictModel):
    epochs: int = 5


class After(StrictModel):
    epochs: int = 5
    noise: float = Field(0.2, description="added later, its default the old behaviour")


def first(ctx):  # stands for a stage function before a refactor moves it
    return None


def moved(ctx):
    return None


def test_a_new_key_at_its_default_or_a_moved_function_keeps_an_identity():
    def identity(function, config, kind="example.kind", schema=1) -> str:
        return Stage("s", function, config, kind=kind, schema=schema).identity({})

    before = identity(first, Before(epochs=7))
    assert identity(moved, After(epochs=7)) == before
    assert identity(first, After(epochs=7, noise=0.3)) != before
    assert identity(first, Before(epochs=7), schema=2) != before
    assert identity(first, Before(epochs=7), kind="other.kind") != before


def test_speed_settings_leave_a_task_runs_identity_alone():
    """``train.ddpg.compile`` set or not, any ``train.env_stepping``: one identity;
    a key that changes results (the update ratio's ``train.cycles``) changes it."""
    base = TaskRunConfig(env="workbench/PickAndMove-v0", method="herlase")

    def identity(**train: object) -> str:
        run = TaskRunConfig.model_validate({"env": base.env, "method": "herlase", "train": train})
        return task_run_stage(run).identity({})

    plain = task_run_stage(base).identity({})
    assert identity(ddpg={"compile": True}) == plain
    assert identity(env_stepping="threads") == identity(env_stepping="processes") == plain
    assert identity(cycles=400) != plain


def write_pin() -> None:
    PIN.parent.mkdir(exist_ok=True)
    PIN.write_text(json.dumps(stage_kinds(), indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    write_pin()

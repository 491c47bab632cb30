"""The run schema: one training run of one method on one task with one seed.

The learner (``workbench.rl``, ``workbench.methods``) takes a ``TaskRunConfig``; the pipeline
builds them from a profile (``workbench.pipeline.profile``), ``workbench train`` from its
options. The sections a method owns come from ``workbench.methods.METHODS``: the schema is
built from the registry (a plug-in's section too), so a run holds a field per section.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any

from pydantic import AfterValidator, BaseModel, Field, create_model, model_validator

from workbench.config import Seed, StrictModel, with_settings
from workbench.envs.registry import TASK_ENVS, check_env_id, check_env_kwargs
from workbench.methods import (
    METHODS,
    Method,
    MethodRun,
    schema_sections,
    section_owners,
    sections,
    skill_methods,
)
from workbench.rl.config import TrainConfig
from workbench.rl.run_spec import RunSpec
from workbench.skills.library import SKILL_SETS, check_skill_set

if TYPE_CHECKING:
    from workbench.skills.loaded import SkillLibrary

EnvId = Annotated[str, AfterValidator(check_env_id)]
SkillSet = Annotated[str, AfterValidator(check_skill_set)]


def section_fields(*, in_profile: bool) -> dict[str, Any]:
    """A field per registered section: a task run's defaults to None (the run's method fills
    its own), a profile's to the section's defaults."""
    fields: dict[str, Any] = {}
    for name, section in schema_sections().items():
        owners = " and ".join(section_owners(name))
        model = section.model
        if in_profile:
            fields[name] = (model, Field(model(), description=f"{section.description} ({owners})"))
        else:
            described = f"{section.description} ({owners} only; default: {model.__name__}())"
            fields[name] = (model | None, Field(None, description=described))
    return fields


class TaskRunFields(StrictModel):
    """One training run of one method on one task with one seed."""

    env: EnvId = Field(description="goal-env id of the task")
    env_kwargs: dict[str, Any] = Field(
        {},
        description="keyword arguments of gym.make for the task, e.g. in_hand_probability: "
        "1.0; the test variant's own arguments apply over them",
    )
    method: Method = Field("her", description="exploration / learning method")
    variant: str | None = Field(
        None,
        description="the name of the profile's variant of the method this run is (its line "
        "in the report), with that variant's keys set; None for the method as it is",
    )
    seed: Seed = Field(0, description="seeds torch, numpy and the envs")
    skill_set: SkillSet | None = Field(
        None, description="skills a skill-based method explores with (default K1)"
    )
    train: TrainConfig = TrainConfig()

    @model_validator(mode="before")
    @classmethod
    def _method_sections(cls, data: Any) -> Any:
        """Sections of other methods are dropped, so they do not enter the run's identity; a
        method that trains LayerNorm networks gets them."""
        if not isinstance(data, dict):
            return data
        method = data.get("method", "her")
        spec = METHODS.get(method) if isinstance(method, str) else None
        if spec is None:
            return data  # the field's own check names the allowed methods
        data = dict(data)
        data["skill_set"] = (data.get("skill_set") or "K1") if spec.uses_skills else None
        for section in sections():
            owned = spec.sections.get(section)
            data[section] = (data.get(section) or owned.model()) if owned is not None else None
        if spec.layer_norm:
            train = data.get("train", {})
            if isinstance(train, BaseModel):  # a copy, not a dump: that keeps env_stepping
                data["train"] = with_settings(train, [(["network", "layer_norm"], True)])
            else:
                network = {**train.get("network", {}), "layer_norm": True}
                data["train"] = {**train, "network": network}
        return data

    @model_validator(mode="after")
    def _skills_fit_the_task(self) -> TaskRunFields:
        check_skills_fit(self.method, self.env)
        check_env_kwargs(self.env, self.env_kwargs)
        return self

    @property
    def label(self) -> str:
        """The method (or its variant) as runs are grouped: with its skill set where it uses
        skills."""
        return method_label(self.tags())

    def method_run(self, skills: SkillLibrary | None = None) -> MethodRun:
        """The run as its method's code takes it: the learner's spec, the method's own
        sections, its skill set and ``skills``."""
        spec = RunSpec(self.env, self.seed, self.train, self.env_kwargs)
        owned = {name: getattr(self, name) for name in METHODS[self.method].sections}
        return MethodRun(self.method, spec, owned, self.skill_set, skills)

    def tags(self) -> dict[str, str]:
        """The MLflow tags of the run's stage: task, method, seed, and the skill set of a
        skill-based method (what the report and the dashboard group runs by)."""
        tags = {"task": self.env, "method": self.method, "seed": str(self.seed)}
        if self.skill_set is not None:
            tags["skill_set"] = self.skill_set
        if self.variant is not None:
            tags["variant"] = self.variant
        return tags


if TYPE_CHECKING:
    TaskRunConfig = TaskRunFields
else:
    TaskRunConfig = create_model(
        "TaskRunConfig",
        __base__=TaskRunFields,
        __module__=__name__,
        __doc__=TaskRunFields.__doc__,
        **section_fields(in_profile=False),
    )

RUN_SECTIONS = ("train", *sections(), "env_kwargs")
"""The sections of a task run that ``workbench train``'s overrides take by their names."""


def method_label(tags: Mapping[str, str | None]) -> str:
    """How runs are grouped into a line: the method, or the profile's variant of it, with
    the skill set of a skill-based one."""
    name = tags.get("variant") or tags["method"]
    assert name is not None, "a run's method"
    skill_set = tags.get("skill_set")
    return f"{name}-{skill_set}" if skill_set else name


def split_method_label(label: str) -> tuple[str, str | None]:
    """``method_label``'s inverse: the line's method or variant name and its skill set
    (``herlase-K1`` -> ``("herlase", "K1")``; ``her-grip-policy`` -> ``("her-grip-policy",
    None)``)."""
    head, _, tail = label.rpartition("-")
    return (head, tail) if head and tail in SKILL_SETS else (label, None)


def check_skills_fit(method: str, env: str) -> None:
    """ValueError unless ``method`` can run on ``env`` (a skill-based one needs a paper task)."""
    if method in skill_methods() and env not in TASK_ENVS:
        raise ValueError(
            f"method '{method}' explores with the skills, which need one of the paper's tasks, "
            f"not '{env}'; allowed: {', '.join(TASK_ENVS)}"
        )

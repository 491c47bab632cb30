"""The pipeline config (what a profile in ``pipelines/`` holds) and the stage graph it defines."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, Field, field_validator, model_validator

from workbench.config import StrictModel
from workbench.envs.registry import TASK_ENVS, check_env_id
from workbench.explore import SKILL_METHODS
from workbench.explore.lookahead import LookaheadConfig
from workbench.explore.param_noise import ParamNoiseConfig
from workbench.pipeline.skill_stages import skill_stage_name, skill_stages
from workbench.pipeline.stage import Stage
from workbench.pipeline.stages import train_task
from workbench.rl.config import TrainConfig
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import SKILLS, check_skill_set

EnvId = Annotated[str, AfterValidator(check_env_id)]
Method = Literal["her", "her_paramnoise", "pas", "her_pas", "herlase"]
SkillSet = Annotated[str, AfterValidator(check_skill_set)]


class TaskRunConfig(StrictModel):
    """One training run of one method on one task with one seed."""

    env: EnvId = Field(description="goal-env id of the task")
    method: Method = Field("her", description="exploration / learning method")
    seed: int = Field(0, ge=0, description="seeds torch, numpy and the envs")
    skill_set: SkillSet | None = Field(
        None, description="skills a skill-based method explores with (default K1)"
    )
    train: TrainConfig = TrainConfig()
    lookahead: LookaheadConfig | None = Field(
        None, description="HERLASE's planning (herlase only; default: LookaheadConfig())"
    )
    param_noise: ParamNoiseConfig | None = Field(
        None, description="parameter noise (her_paramnoise only; default: ParamNoiseConfig())"
    )

    @model_validator(mode="before")
    @classmethod
    def _method_sections(cls, data: Any) -> Any:
        """Sections of other methods are dropped, so they do not enter the run's identity;
        her_paramnoise trains LayerNorm networks (Plappert et al.: the perturbation of a
        normalised layer stays meaningful)."""
        if not isinstance(data, dict):
            return data
        method = data.get("method", "her")
        data = dict(data)
        data["skill_set"] = (data.get("skill_set") or "K1") if method in SKILL_METHODS else None
        for section, (owner, default) in METHOD_SECTIONS.items():
            data[section] = (data.get(section) or default()) if method == owner else None
        if method == "her_paramnoise":
            train = data.get("train", {})
            train = train.model_dump() if isinstance(train, BaseModel) else dict(train)
            train["network"] = {**train.get("network", {}), "layer_norm": True}
            data["train"] = train
        return data

    @model_validator(mode="after")
    def _skills_fit_the_task(self) -> TaskRunConfig:
        _check_skills_fit(self.method, self.env)
        return self


METHOD_SECTIONS = {
    "lookahead": ("herlase", LookaheadConfig),
    "param_noise": ("her_paramnoise", ParamNoiseConfig),
}


def _check_skills_fit(method: str, env: str) -> None:
    if method in SKILL_METHODS and env not in TASK_ENVS:
        raise ValueError(
            f"method '{method}' explores with the skills, which need one of the paper's tasks, "
            f"not '{env}'; allowed: {', '.join(TASK_ENVS)}"
        )


class PipelineConfig(StrictModel):
    """A profile: which tasks, methods and seeds, at which budgets."""

    experiment: str = Field(min_length=1, description="MLflow experiment holding the runs")
    tasks: list[EnvId] = Field(min_length=1, description="goal-env ids to train on")
    methods: list[Method] = Field(["her"], min_length=1, description="methods to compare")
    seeds: list[Annotated[int, Field(ge=0)]] = Field([0], min_length=1, description="seeds")
    skill_sets: list[SkillSet] = Field(
        ["K1"], min_length=1, description="skill sets of the skill-based methods (K1, K2, K3)"
    )
    train: TrainConfig = TrainConfig()
    lookahead: LookaheadConfig = LookaheadConfig()
    param_noise: ParamNoiseConfig = ParamNoiseConfig()
    skills: SkillLibraryConfig = SkillLibraryConfig()

    @model_validator(mode="after")
    def _skill_methods_on_tasks(self) -> PipelineConfig:
        for method in self.methods:
            for task in self.tasks:
                _check_skills_fit(method, task)
        return self

    @field_validator("seeds", "tasks", "methods", "skill_sets")
    @classmethod
    def _no_repeats(cls, values: list) -> list:
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise ValueError(f"listed more than once: {', '.join(repeated)}")
        return values


LIBRARY_OUTPUTS = tuple(skill_stage_name(s, step) for s in SKILLS for step in ("train", "fit"))


def task_run_stage(run: TaskRunConfig) -> Stage:
    """The stage of one task run; a skill-based method's run needs the skill library."""
    uses_skills = run.method in SKILL_METHODS
    label = f"{run.method}-{run.skill_set}" if uses_skills else run.method
    tags = {"task": run.env, "method": run.method, "seed": str(run.seed)}
    if uses_skills:
        tags["skill_set"] = run.skill_set
    return Stage(
        name=f"train/{run.env}/{label}/seed{run.seed}",
        run=train_task,
        config=run,
        needs=LIBRARY_OUTPUTS if uses_skills else (),
        tags=tags,
        version=2,  # 2: policy.pt describes itself (workbench.rl.policy_file)
    )


def with_library(stages: list[Stage], library: SkillLibraryConfig) -> list[Stage]:
    """``stages`` preceded by the skill library's, when one of them needs it."""
    if any(set(stage.needs) & set(LIBRARY_OUTPUTS) for stage in stages):
        return skill_stages(library) + stages
    return stages


def build_stages(config: PipelineConfig) -> list[Stage]:
    """Task runs of every (task, method, seed), and of every skill set for the skill-based
    methods, after the skill library's stages (trained skills, fitted models) they need."""
    stages = [
        task_run_stage(
            TaskRunConfig(
                env=task,
                method=method,
                seed=seed,
                skill_set=skill_set,
                train=config.train,
                lookahead=config.lookahead,
                param_noise=config.param_noise,
            )
        )
        for task in config.tasks
        for method in config.methods
        for skill_set in (config.skill_sets if method in SKILL_METHODS else [None])
        for seed in config.seeds
    ]
    return with_library(stages, config.skills)

"""The pipeline config (what a profile in ``pipelines/`` holds) and the stage graph it defines."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, field_validator, model_validator

from workbench.config import StrictModel
from workbench.envs.registry import check_env_id
from workbench.explore import SKILL_METHODS
from workbench.explore.lookahead import LookaheadConfig
from workbench.pipeline.skill_stages import skill_stage_name, skill_stages
from workbench.pipeline.stage import Stage
from workbench.pipeline.stages import train_task
from workbench.rl.config import TrainConfig
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import SKILLS, check_skill_set

EnvId = Annotated[str, AfterValidator(check_env_id)]
Method = Literal["her", "herlase"]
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

    @model_validator(mode="before")
    @classmethod
    def _method_sections(cls, data: Any) -> Any:
        """Sections of other methods are dropped, so they do not enter the run's identity."""
        if not isinstance(data, dict):
            return data
        method = data.get("method", "her")
        data = dict(data)
        data["skill_set"] = (data.get("skill_set") or "K1") if method in SKILL_METHODS else None
        if method == "herlase":
            data["lookahead"] = data.get("lookahead") or LookaheadConfig()
        else:
            data["lookahead"] = None
        return data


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
    skills: SkillLibraryConfig = SkillLibraryConfig()

    @field_validator("seeds", "tasks", "methods", "skill_sets")
    @classmethod
    def _no_repeats(cls, values: list) -> list:
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise ValueError(f"listed more than once: {', '.join(repeated)}")
        return values


def task_run_stage(run: TaskRunConfig, needs: tuple[str, ...] = ()) -> Stage:
    label = run.method if run.skill_set is None else f"{run.method}-{run.skill_set}"
    tags = {"task": run.env, "method": run.method, "seed": str(run.seed)}
    if run.skill_set is not None:
        tags["skill_set"] = run.skill_set
    return Stage(
        name=f"train/{run.env}/{label}/seed{run.seed}",
        run=train_task,
        config=run,
        needs=needs,
        tags=tags,
        version=2,  # 2: policy.pt describes itself (workbench.rl.policy_file)
    )


def build_stages(config: PipelineConfig) -> list[Stage]:
    """Task runs of every (task, method, seed), and of every skill set for the skill-based
    methods, which need the skill library's stages (trained skills, fitted models)."""
    library = tuple(skill_stage_name(s, step) for s in SKILLS for step in ("train", "fit"))
    stages: list[Stage] = []
    for task in config.tasks:
        for method in config.methods:
            uses_skills = method in SKILL_METHODS
            for skill_set in config.skill_sets if uses_skills else [None]:
                for seed in config.seeds:
                    run = TaskRunConfig(
                        env=task,
                        method=method,
                        seed=seed,
                        skill_set=skill_set,
                        train=config.train,
                        lookahead=config.lookahead,
                    )
                    stages.append(task_run_stage(run, library if uses_skills else ()))
    if any(method in SKILL_METHODS for method in config.methods):
        stages = skill_stages(config.skills) + stages
    return stages

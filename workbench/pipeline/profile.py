"""The pipeline config (what a profile in ``pipelines/`` holds) and the stage graph it defines."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field, field_validator

from workbench.config import StrictModel
from workbench.envs.registry import check_env_id
from workbench.pipeline.stage import Stage
from workbench.pipeline.stages import train_task
from workbench.rl.config import TrainConfig
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import check_skill_set

EnvId = Annotated[str, AfterValidator(check_env_id)]
Method = Literal["her"]
SkillSet = Annotated[str, AfterValidator(check_skill_set)]


class TaskRunConfig(StrictModel):
    """One training run of one method on one task with one seed."""

    env: EnvId = Field(description="goal-env id of the task")
    method: Method = Field("her", description="exploration / learning method")
    seed: int = Field(0, ge=0, description="seeds torch, numpy and the envs")
    skill_set: SkillSet = Field("K1", description="skills a skill-based method may use")
    train: TrainConfig = TrainConfig()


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
    skills: SkillLibraryConfig = SkillLibraryConfig()

    @field_validator("seeds", "tasks", "methods", "skill_sets")
    @classmethod
    def _no_repeats(cls, values: list) -> list:
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise ValueError(f"listed more than once: {', '.join(repeated)}")
        return values


def task_run_stage(run: TaskRunConfig) -> Stage:
    return Stage(
        name=f"train/{run.env}/{run.method}/seed{run.seed}",
        run=train_task,
        config=run,
        tags={"task": run.env, "method": run.method, "seed": str(run.seed)},
        version=2,  # 2: policy.pt describes itself (workbench.rl.policy_file)
    )


def build_stages(config: PipelineConfig) -> list[Stage]:
    return [
        task_run_stage(TaskRunConfig(env=task, method=method, seed=seed, train=config.train))
        for task in config.tasks
        for method in config.methods
        for seed in config.seeds
    ]

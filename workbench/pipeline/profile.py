"""The pipeline config (what a profile in ``pipelines/`` holds) and the stage graph it defines."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, Field, model_validator

from workbench.config import StrictModel
from workbench.envs.registry import TASK_ENVS, check_env_id, check_env_kwargs
from workbench.explore import SKILL_METHODS
from workbench.explore.lookahead import LookaheadConfig
from workbench.explore.param_noise import ParamNoiseConfig
from workbench.pipeline.skill_stages import skill_stage_name, skill_stages
from workbench.pipeline.stage import Stage
from workbench.pipeline.stages import report_runs, time_search, train_task
from workbench.rl.config import TrainConfig
from workbench.rl.pas import MACRO_METHODS, MacroConfig
from workbench.search.lookahead import SearchConfig
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import SKILLS, check_skill_set

EnvId = Annotated[str, AfterValidator(check_env_id)]
Method = Literal["her", "her_paramnoise", "pas", "her_pas", "herlase"]
SkillSet = Annotated[str, AfterValidator(check_skill_set)]


class TaskRunConfig(StrictModel):
    """One training run of one method on one task with one seed."""

    LATER_FIELDS = ("env_kwargs", "macro")

    env: EnvId = Field(description="goal-env id of the task")
    env_kwargs: dict[str, Any] = Field(
        {},
        description="keyword arguments of gym.make for the task, e.g. in_hand_probability: "
        "1.0; the test variant's own arguments apply over them",
    )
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
    macro: MacroConfig | None = Field(
        None, description="the meta-controller (pas and her_pas only; default: MacroConfig())"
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
        for section, (owners, default) in METHOD_SECTIONS.items():
            data[section] = (data.get(section) or default()) if method in owners else None
        if method == "her_paramnoise":
            train = data.get("train", {})
            train = train.model_dump() if isinstance(train, BaseModel) else dict(train)
            train["network"] = {**train.get("network", {}), "layer_norm": True}
            data["train"] = train
        return data

    @model_validator(mode="after")
    def _skills_fit_the_task(self) -> TaskRunConfig:
        _check_skills_fit(self.method, self.env)
        check_env_kwargs(self.env, self.env_kwargs)
        return self


# the sections of a task run that `workbench train` overrides take by their names
RUN_SECTIONS = ("train", "lookahead", "param_noise", "macro", "env_kwargs")

METHOD_SECTIONS = {
    "lookahead": (("herlase",), LookaheadConfig),
    "param_noise": (("her_paramnoise",), ParamNoiseConfig),
    "macro": (MACRO_METHODS, MacroConfig),
}


def _check_skills_fit(method: str, env: str) -> None:
    if method in SKILL_METHODS and env not in TASK_ENVS:
        raise ValueError(
            f"method '{method}' explores with the skills, which need one of the paper's tasks, "
            f"not '{env}'; allowed: {', '.join(TASK_ENVS)}"
        )


def _no_repeats(values: list) -> list:
    repeated = sorted({str(v) for v in values if values.count(v) > 1})
    if repeated:
        raise ValueError(f"listed more than once: {', '.join(repeated)}")
    return values


Listed = AfterValidator(_no_repeats)
Seeds = Annotated[list[Annotated[int, Field(ge=0)]], Listed]


class RunGrid(StrictModel):
    """A further grid of task runs with a figure of its own (the paper's skill-set and
    high-wall experiments); runs it shares with the main grid are run once."""

    tasks: Annotated[list[EnvId], Listed] = Field(min_length=1, description="goal-env ids")
    methods: Annotated[list[Method], Listed] = Field(["herlase"], min_length=1)
    skill_sets: Annotated[list[SkillSet], Listed] = Field(["K1"], min_length=1)
    seeds: Seeds | None = Field(None, min_length=1, description="default: the profile's seeds")

    @model_validator(mode="after")
    def _skill_methods_on_tasks(self) -> RunGrid:
        for method in self.methods:
            for task in self.tasks:
                _check_skills_fit(method, task)
        return self


class TimingConfig(StrictModel):
    """The branching-factor timing table (``workbench bench search`` as a stage): planning
    time per episode on the fitted skill models. Measured while other stages may share the
    cores: for clean figures run it alone (``--jobs 1``) or use the bench command."""

    task: EnvId = Field("workbench/PickAndMove-v0", description="task env id")
    branching_factors: Annotated[list[Annotated[int, Field(ge=1)]], Listed] = Field(
        [5, 10, 15], min_length=1, description="B values (H is lookahead.search.max_height)"
    )
    episodes: int = Field(5, ge=1, description="episodes per measurement")

    @model_validator(mode="after")
    def _a_task(self) -> TimingConfig:
        _check_skills_fit("herlase", self.task)
        return self


class PipelineConfig(StrictModel):
    """A profile: which tasks, methods and seeds, at which budgets."""

    experiment: str = Field(min_length=1, description="MLflow experiment holding the runs")
    tasks: Annotated[list[EnvId], Listed] = Field(
        min_length=1, description="goal-env ids to train on"
    )
    methods: Annotated[list[Method], Listed] = Field(
        ["her"], min_length=1, description="methods to compare"
    )
    seeds: Seeds = Field([0], min_length=1, description="seeds")
    skill_sets: Annotated[list[SkillSet], Listed] = Field(
        ["K1"], min_length=1, description="skill sets of the skill-based methods (K1, K2, K3)"
    )
    experiments: dict[str, RunGrid] = Field(
        {}, description="further grids of task runs by name, each with its own figure"
    )
    timing: TimingConfig | None = Field(None, description="the branching-factor timing table")
    report: bool = Field(True, description="end with the report stage (figures and tables)")
    env_kwargs: dict[EnvId, dict[str, Any]] = Field(
        {}, description="per task id, keyword arguments of gym.make (see TaskRunConfig)"
    )
    train: TrainConfig = TrainConfig()
    lookahead: LookaheadConfig = LookaheadConfig()
    param_noise: ParamNoiseConfig = ParamNoiseConfig()
    macro: MacroConfig = MacroConfig()
    skills: SkillLibraryConfig = SkillLibraryConfig()

    @model_validator(mode="after")
    def _skill_methods_on_tasks(self) -> PipelineConfig:
        for method in self.methods:
            for task in self.tasks:
                _check_skills_fit(method, task)
        if MAIN_FIGURE in self.experiments:
            raise ValueError(f"'{MAIN_FIGURE}' names the main grid; name the experiment otherwise")
        tasks = {task for grid in self.grids().values() for task in grid.tasks}
        for task, kwargs in self.env_kwargs.items():
            if task not in tasks:
                raise ValueError(
                    f"env_kwargs for '{task}', which no grid trains on; tasks: "
                    f"{', '.join(sorted(tasks))}"
                )
            check_env_kwargs(task, kwargs)
        return self

    def grids(self) -> dict[str, RunGrid]:
        """The main grid (tasks x methods x skill sets x seeds) and every further one."""
        main = RunGrid(tasks=self.tasks, methods=self.methods, skill_sets=self.skill_sets)
        grids = {MAIN_FIGURE: main, **self.experiments}
        return {
            name: grid.model_copy(update={"seeds": grid.seeds or self.seeds})
            for name, grid in grids.items()
        }


MAIN_FIGURE = "main"


LIBRARY_OUTPUTS = tuple(skill_stage_name(s, step) for s in SKILLS for step in ("train", "fit"))


def task_run_stage(run: TaskRunConfig) -> Stage:
    """The stage of one task run; a skill-based method's run needs the skill library."""
    uses_skills = run.method in SKILL_METHODS
    label = f"{run.method}-{run.skill_set}" if uses_skills else run.method
    return Stage(
        name=f"train/{run.env}/{label}/seed{run.seed}",
        run=train_task,
        config=run,
        needs=LIBRARY_OUTPUTS if uses_skills else (),
        tags=run_tags(run),
        version=2,  # 2: policy.pt describes itself (workbench.rl.policy_file)
    )


def run_tags(run: TaskRunConfig) -> dict[str, str]:
    """The MLflow tags of a task run's stage: task, method, seed, and the skill set of a
    skill-based method (what the report and the dashboard group runs by)."""
    tags = {"task": run.env, "method": run.method, "seed": str(run.seed)}
    if run.skill_set is not None:
        tags["skill_set"] = run.skill_set
    return tags


def with_library(stages: list[Stage], library: SkillLibraryConfig) -> list[Stage]:
    """``stages`` preceded by the skill library's, when one of them needs it."""
    if any(set(stage.needs) & set(LIBRARY_OUTPUTS) for stage in stages):
        return skill_stages(library) + stages
    return stages


def build_stages(config: PipelineConfig) -> list[Stage]:
    """Task runs of every grid's (task, method, skill set, seed), each run once, after the
    skill library's stages they need; then the timing table and the report, when asked for."""
    runs: dict[str, Stage] = {}
    figures: dict[str, list[str]] = {}
    for name, grid in config.grids().items():
        figures[name] = []
        for task in grid.tasks:
            for method in grid.methods:
                for skill_set in grid.skill_sets if method in SKILL_METHODS else [None]:
                    for seed in grid.seeds:
                        stage = task_run_stage(
                            TaskRunConfig(
                                env=task,
                                env_kwargs=config.env_kwargs.get(task, {}),
                                method=method,
                                seed=seed,
                                skill_set=skill_set,
                                train=config.train,
                                lookahead=config.lookahead,
                                param_noise=config.param_noise,
                                macro=config.macro,
                            )
                        )
                        runs.setdefault(stage.name, stage)
                        figures[name].append(stage.name)
    stages = list(runs.values())
    if config.timing is not None:
        stages.append(timing_stage(config.timing, config.lookahead.search))
    if config.report:
        stages.append(report_stage(config.experiment, figures, config.timing is not None))
    return with_library(stages, config.skills)


TIMING_STAGE = "timing"
REPORT_STAGE = "report"


class TimingRun(StrictModel):
    timing: TimingConfig
    search: SearchConfig


def timing_stage(timing: TimingConfig, search: SearchConfig) -> Stage:
    return Stage(
        name=TIMING_STAGE,
        run=time_search,
        config=TimingRun(timing=timing, search=search),
        needs=LIBRARY_OUTPUTS,
    )


class ReportRun(StrictModel):
    experiment: str
    figures: dict[str, list[str]] = Field(description="figure name -> its task-run stages")
    timing: bool = False


def report_stage(experiment: str, figures: dict[str, list[str]], timing: bool) -> Stage:
    runs = tuple(dict.fromkeys(name for names in figures.values() for name in names))
    return Stage(
        name=REPORT_STAGE,
        run=report_runs,
        config=ReportRun(experiment=experiment, figures=figures, timing=timing),
        needs=runs + ((TIMING_STAGE,) if timing else ()),
    )

"""The pipeline config (what a profile in ``pipelines/`` holds) and the stage graph it defines."""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

from pydantic import AfterValidator, Field, create_model, model_validator

from workbench.config import ExperimentName, Seed, StrictModel, parse_override, with_settings
from workbench.envs.registry import check_env_kwargs, episode_steps
from workbench.errors import WorkbenchInputError
from workbench.methods import METHODS, Method, sections, skill_methods
from workbench.methods.herlase.config import LookaheadConfig
from workbench.pipeline.skill_stages import skill_stage_name, skill_stages
from workbench.pipeline.stage import Stage
from workbench.pipeline.stages import TASK_RUN_KIND, report_runs, time_search, train_task
from workbench.report import MAIN_FIGURE
from workbench.rl.config import TrainConfig
from workbench.run_config import (
    EnvId,
    SkillSet,
    TaskRunConfig,
    check_skills_fit,
    method_label,
    section_fields,
)
from workbench.search.config import MAX_BRANCHING, SearchConfig
from workbench.skills.config import SkillLibraryConfig
from workbench.skills.library import SKILLS


def _no_repeats(values: list) -> list:
    repeated = sorted({str(v) for v in values if values.count(v) > 1})
    if repeated:
        raise ValueError(f"listed more than once: {', '.join(repeated)}")
    return values


Listed = AfterValidator(_no_repeats)
Seeds = Annotated[list[Seed], Listed]


VARIANT_NAME = re.compile(r"[a-z0-9][a-z0-9_-]*")


class Variant(StrictModel):
    """A method run with keys of its own, a line of its own in the figures and tables under
    its name (the profile's ``variants``), listed in ``methods`` as a method is."""

    method: Method = Field(description="the method the variant runs")
    set: list[str] = Field(
        min_length=1, description="dotted overrides of its task runs, e.g. train.noise.grip=policy"
    )

    @model_validator(mode="after")
    def _overrides_parse(self) -> Variant:
        for text in self.set:
            parse_override(text)
        return self


MethodOrVariant = Annotated[str, Field(min_length=1)]


class RunGrid(StrictModel):
    """A further grid of task runs with a figure of its own (the paper's skill-set and
    high-wall experiments); runs it shares with the main grid are run once."""

    tasks: Annotated[list[EnvId], Listed] = Field(min_length=1, description="goal-env ids")
    methods: Annotated[list[MethodOrVariant], Listed] = Field(
        ["herlase"], min_length=1, description="methods, or variants of the profile's"
    )
    skill_sets: Annotated[list[SkillSet], Listed] = Field(["K1"], min_length=1)
    seeds: Seeds | None = Field(None, min_length=1, description="default: the profile's seeds")

    def cells(self, variants: Mapping[str, Variant]) -> Iterator[tuple[str, str, str | None, int]]:
        """(task, method or variant, skill set, seed) of every run, a skill set only for a
        skill-based method (seeds: those filled in by ``PipelineConfig.grids``)."""
        for task in self.tasks:
            for name in self.methods:
                method = variants[name].method if name in variants else name
                for skill_set in self.skill_sets if method in skill_methods() else [None]:
                    for seed in self.seeds or []:
                        yield task, name, skill_set, seed

    def lines(self, variants: Mapping[str, Variant]) -> dict[str, set[str]]:
        """Per task, the labels (``method_label``'s) of the lines the grid plans there."""
        lines: dict[str, set[str]] = {task: set() for task in self.tasks}
        for task, name, skill_set, _ in self.cells(variants):
            lines[task].add(method_label({"method": name, "skill_set": skill_set}))
        return lines


class TimingConfig(StrictModel):
    """The branching-factor timing table (``workbench bench search`` as a stage): planning
    time per episode on the fitted skill models. Measured while other stages may share the
    cores: for clean figures run it alone (``--jobs 1``) or use the bench command."""

    task: EnvId = Field("workbench/PickAndMove-v0", description="task env id")
    branching_factors: Annotated[list[Annotated[int, Field(ge=1, le=MAX_BRANCHING)]], Listed] = (
        Field([5, 10, 15], min_length=1, description="B values (H is lookahead.search.max_height)")
    )
    episodes: int = Field(5, ge=1, le=10_000, description="episodes per measurement")

    @model_validator(mode="after")
    def _a_task(self) -> TimingConfig:
        check_skills_fit("herlase", self.task)
        return self


SectionT = TypeVar("SectionT", bound=StrictModel)


class ProfileFields(StrictModel):
    """A profile: which tasks, methods and seeds, at which budgets."""

    experiment: ExperimentName = Field(description="MLflow experiment holding the runs")
    tasks: Annotated[list[EnvId], Listed] = Field(
        min_length=1, description="goal-env ids to train on"
    )
    methods: Annotated[list[MethodOrVariant], Listed] = Field(
        ["her"], min_length=1, description="methods to compare, or variants of them"
    )
    seeds: Seeds = Field([0], min_length=1, description="seeds")
    skill_sets: Annotated[list[SkillSet], Listed] = Field(
        ["K1"], min_length=1, description="skill sets of the skill-based methods (K1, K2, K3)"
    )
    variants: dict[str, Variant] = Field(
        {},
        description="methods run with keys of their own, by name, each a line of its own "
        "(e.g. her-grip-policy: {method: her, set: [train.noise.grip=policy]})",
    )
    experiments: dict[str, RunGrid] = Field(
        {}, description="further grids of task runs by name, each with its own figure"
    )
    timing: TimingConfig | None = Field(None, description="the branching-factor timing table")
    report: bool = Field(True, description="end with the report stage (figures and tables)")
    env_kwargs: dict[EnvId, dict[str, Any]] = Field(
        {},
        description="per task id, keyword arguments of gym.make (see TaskRunConfig); "
        "those of a task no grid trains on are checked and unused",
    )
    train: TrainConfig = TrainConfig()
    skills: SkillLibraryConfig = SkillLibraryConfig()

    def section(self, model: type[SectionT]) -> SectionT:
        """The methods' section of type ``model`` (a profile holds every one), whatever key
        it is registered under: its fields are the registry's, which no type checker sees."""
        (key,) = [name for name, section in sections().items() if section.model is model]
        return getattr(self, key)

    @model_validator(mode="after")
    def _methods_on_tasks(self) -> ProfileFields:
        for name in self.variants:
            if not VARIANT_NAME.fullmatch(name) or name in METHODS:
                raise ValueError(
                    f"variant name '{name}' must be lower-case letters, digits, '-' and '_', "
                    f"and no method's ({', '.join(METHODS)})"
                )
        grids: dict[str, ProfileFields | RunGrid] = {
            "": self,
            **{f"experiments.{k}.": g for k, g in self.experiments.items()},
        }
        for where, grid in grids.items():
            for name in grid.methods:
                if name not in METHODS and name not in self.variants:
                    raise ValueError(
                        f"'{where}methods': '{name}' is neither a method ({', '.join(METHODS)}) "
                        f"nor a variant of this profile ({', '.join(self.variants) or 'none'})"
                    )
                method = self.variants[name].method if name in self.variants else name
                for task in grid.tasks:
                    try:
                        check_skills_fit(method, task)
                    except ValueError as error:
                        raise ValueError(f"'{where}methods': {error}") from None
        if MAIN_FIGURE in self.experiments:
            raise ValueError(f"'{MAIN_FIGURE}' names the main grid; name the experiment otherwise")
        # Arguments for a task no grid trains on are checked and left unused, so that
        # ``tasks=[...]`` narrows a profile whose env_kwargs name several tasks.
        for task, kwargs in self.env_kwargs.items():
            check_env_kwargs(task, kwargs)
        return self

    def task_run(
        self,
        env: str,
        method: str,
        seed: int = 0,
        skill_set: str | None = None,
        train: TrainConfig | None = None,
    ) -> TaskRunConfig:
        """The task run of (env, method or variant, seed, skill set) under this profile's
        settings (its ``train`` section unless another is given), a variant's keys set."""
        variant = self.variants.get(method)
        run = TaskRunConfig(
            env=env,
            env_kwargs=self.env_kwargs.get(env, {}),
            method=variant.method if variant else method,
            variant=method if variant else None,
            seed=seed,
            skill_set=skill_set,
            train=train or self.train,
            # every method's section (the run keeps its own method's)
            **{section: getattr(self, section) for section in sections()},
        )
        if variant is None:
            return run
        try:
            return with_settings(run, (parse_override(text) for text in variant.set))
        except WorkbenchInputError as error:
            raise WorkbenchInputError(f"variant '{method}': {error}") from None

    def grids(self) -> dict[str, RunGrid]:
        """The main grid (tasks x methods x skill sets x seeds) and every further one."""
        main = RunGrid(tasks=self.tasks, methods=self.methods, skill_sets=self.skill_sets)
        grids = {MAIN_FIGURE: main, **self.experiments}
        return {
            name: grid.model_copy(update={"seeds": grid.seeds or self.seeds})
            for name, grid in grids.items()
        }


if TYPE_CHECKING:
    PipelineConfig = ProfileFields
else:  # with a field per method's section, a plug-in's too
    PipelineConfig = create_model(
        "PipelineConfig",
        __base__=ProfileFields,
        __module__=__name__,
        __doc__=ProfileFields.__doc__,
        **section_fields(in_profile=True),
    )


LIBRARY_OUTPUTS = tuple(skill_stage_name(s, step) for s in SKILLS for step in ("train", "fit"))


def task_run_stage(run: TaskRunConfig) -> Stage:
    """The stage of one task run; a skill-based method's run needs the skill library."""
    return Stage(
        name=f"train/{run.env}/{run.label}/seed{run.seed}",
        kind=TASK_RUN_KIND,
        run=train_task,
        config=run,
        needs=LIBRARY_OUTPUTS if run.method in skill_methods() else (),
        tags=run.tags(),
    )


def run_budget(run: TaskRunConfig) -> tuple[int, int]:
    """(env steps, gradient updates) of a task run, evaluation episodes aside."""
    train = run.train
    steps = (
        train.epochs * train.episodes_per_epoch * (train.episode_length or episode_steps(run.env))
    )
    return steps, train.epochs * train.cycles * train.updates_per_cycle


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
        for task, method, skill_set, seed in grid.cells(config.variants):
            stage = task_run_stage(config.task_run(task, method, seed, skill_set))
            runs.setdefault(stage.name, stage)
            figures[name].append(stage.name)
    stages = list(runs.values())
    if config.timing is not None:
        stages.append(timing_stage(config.timing, config.section(LookaheadConfig).search))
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
        kind="timing",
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
        kind="report",
        run=report_runs,
        config=ReportRun(experiment=experiment, figures=figures, timing=timing),
        needs=runs + ((TIMING_STAGE,) if timing else ()),
    )

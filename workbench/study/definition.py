"""A study definition (``studies/NAME.yaml``): what an Optuna study varies, what it maximises,
and how it samples, prunes and budgets its trials.

Each trial is one set of task runs (one per seed) of the definition's ``run``, with the sampled
values set at their dotted keys (``lookahead.search.branching_factor``, ``skill_set``,
``train.ddpg.actor_lr``, ...). Every key of the search space is checked against the task-run
config, at both ends of its range and for every choice, before the study starts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

import optuna
from pydantic import Field, field_serializer, model_validator

from workbench.config import (
    StrictModel,
    check_speed_settings,
    load_config,
    validate,
    with_values,
    without_speed_settings,
)
from workbench.errors import WorkbenchInputError
from workbench.run_config import TaskRunConfig

if TYPE_CHECKING:
    from rich.console import Console

    from workbench.home import Home
    from workbench.study.trial import TrialRunner

Value = bool | int | float | str
MAX_GRID_POINTS = 100_000
"""The most points a grid study may have (every one is a trial's runs)."""


class IntParam(StrictModel):
    type: Literal["int"]
    low: int
    high: int
    step: int = Field(1, ge=1)
    log: bool = False

    def bounds(self) -> list[Value]:
        return [self.low, self.high]

    def distribution(self) -> optuna.distributions.BaseDistribution:
        """Optuna's distribution of the range (its ValueError names what Optuna refuses)."""
        return optuna.distributions.IntDistribution(
            self.low, self.high, log=self.log, step=self.step
        )

    def points(self) -> int:
        return (self.high - self.low) // self.step + 1

    def suggest(self, trial: optuna.Trial, name: str) -> Value:
        return trial.suggest_int(name, self.low, self.high, step=self.step, log=self.log)


class FloatParam(StrictModel):
    type: Literal["float"]
    low: float
    high: float
    log: bool = False

    def bounds(self) -> list[Value]:
        return [self.low, self.high]

    def distribution(self) -> optuna.distributions.BaseDistribution:
        """Optuna's distribution of the range (its ValueError names what Optuna refuses)."""
        return optuna.distributions.FloatDistribution(self.low, self.high, log=self.log)

    def suggest(self, trial: optuna.Trial, name: str) -> Value:
        return trial.suggest_float(name, self.low, self.high, log=self.log)


class CategoricalParam(StrictModel):
    type: Literal["categorical"]
    choices: list[Value] = Field(min_length=1)

    def bounds(self) -> list[Value]:
        return list(self.choices)

    def distribution(self) -> optuna.distributions.BaseDistribution:
        return optuna.distributions.CategoricalDistribution(self.choices)

    def points(self) -> int:
        return len(self.choices)

    def suggest(self, trial: optuna.Trial, name: str) -> Value:
        chosen = trial.suggest_categorical(name, self.choices)
        assert chosen is not None, "the choices hold no None"
        return chosen


Param = Annotated[IntParam | FloatParam | CategoricalParam, Field(discriminator="type")]


class ObjectiveConfig(StrictModel):
    """What a trial scores: the mean over its seeds of the test-success curve's area (the mean
    success over epochs, in [0, 1]), or of the success at one epoch."""

    metric: Literal["auc", "success_at"] = "auc"
    epoch: int | None = Field(None, ge=1, description="the epoch of 'success_at' (1-based)")

    @model_validator(mode="after")
    def _epoch_for_success_at(self) -> ObjectiveConfig:
        if (self.metric == "success_at") != (self.epoch is not None):
            raise ValueError("'epoch' is required by metric 'success_at' and only by it")
        return self


class SamplerConfig(StrictModel):
    name: Literal["tpe", "random", "grid"] = "tpe"
    seed: int = Field(0, ge=0, description="seed of the first worker; worker i uses seed + i")

    def build(self, space: dict[str, Param], offset: int = 0) -> optuna.samplers.BaseSampler:
        """The sampler of one worker: workers sharing a study sample with different seeds, so
        that they do not propose the same parameters."""
        seed = self.seed + offset
        if self.name == "tpe":
            return optuna.samplers.TPESampler(seed=seed)
        if self.name == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        return optuna.samplers.GridSampler(grid_of(space), seed=seed)


class PrunerConfig(StrictModel):
    """Pruning looks at a trial's mean test success after each epoch: below the median of
    earlier trials' at that epoch (median), worse than the best trial's by a signed-rank test
    (wilcoxon), or below a fixed level (threshold)."""

    name: Literal["median", "wilcoxon", "threshold", "none"] = "median"
    startup_trials: int = Field(3, ge=0, description="trials never pruned (median)")
    warmup_epochs: int = Field(2, ge=0, description="epochs of each trial never pruned")
    lower: float = Field(0.0, ge=0, le=1, description="success a trial must keep (threshold)")

    def build(self) -> optuna.pruners.BasePruner:
        if self.name == "median":
            return optuna.pruners.MedianPruner(  # steps are epochs, from 1: step < warmup + 1
                n_startup_trials=self.startup_trials, n_warmup_steps=self.warmup_epochs + 1
            )
        if self.name == "wilcoxon":
            return optuna.pruners.WilcoxonPruner(n_startup_steps=self.warmup_epochs)
        if self.name == "threshold":
            return optuna.pruners.ThresholdPruner(
                lower=self.lower, n_warmup_steps=self.warmup_epochs + 1
            )
        return optuna.pruners.NopPruner()


class StudyDefinition(StrictModel):
    name: str = Field(min_length=1, description="the Optuna study's name in its storage")
    description: str = ""
    run: dict[str, Any] = Field(
        description="the task run every trial starts from (a TaskRunConfig without a seed)"
    )
    seeds: list[Annotated[int, Field(ge=0)]] = Field([0], min_length=1)
    library: str = Field(
        "paper", description="profile whose skill library the skill-based methods use"
    )
    space: dict[str, Param] = Field(min_length=1, description="dotted key -> parameter")
    objective: ObjectiveConfig = ObjectiveConfig()
    sampler: SamplerConfig = SamplerConfig()
    pruner: PrunerConfig = PrunerConfig()
    n_trials: int = Field(20, ge=1, description="trials of the whole study (all workers)")

    @model_validator(mode="after")
    def _space_fits_the_run(self) -> StudyDefinition:
        if "seed" in self.run:
            raise ValueError("'run' sets no 'seed': the study's 'seeds' list them")
        for key, param in self.space.items():
            try:
                param.distribution()  # what Optuna accepts: low <= high, log > 0, log step 1
            except ValueError as error:
                raise ValueError(f"space '{key}': {error}") from None
            for value in param.bounds():
                try:
                    self.trial_run({key: value}, self.seeds[0])
                except WorkbenchInputError as error:
                    raise ValueError(f"space '{key}' = {value!r}: {error}") from None
        if self.sampler.name == "grid":
            self._check_grid()
        return self

    def _check_grid(self) -> None:
        """A grid study varies no float range and has at most MAX_GRID_POINTS points."""
        for key, param in self.space.items():
            if isinstance(param, FloatParam):
                raise ValueError(f"the grid sampler needs no float range; '{key}' is one")
        points = grid_points(self.space)
        if points > MAX_GRID_POINTS:
            raise ValueError(
                f"the grid has {points:,} points; at most {MAX_GRID_POINTS:,} (narrow a range "
                "or raise its step)"
            )

    @field_serializer("run")
    def _run_without_speed_settings(self, run: dict[str, Any]) -> dict[str, Any]:
        """The dump (what the storage and MLflow keep, what two definitions are compared by)
        holds no speed setting, like every run config's: this machine's stay with it."""
        return without_speed_settings(TaskRunConfig, run)

    storage_attr: ClassVar[str] = "workbench.definition"  # the study's user attribute holding it
    rename_hint: ClassVar[str] = "choose another name (name=...)"
    budget_keys: ClassVar[tuple[str, ...]] = ("n_trials",)

    @property
    def experiment(self) -> str:
        """The MLflow experiment of the study's runs."""
        return f"study-{self.name}"

    def sampler_for(self, offset: int) -> optuna.samplers.BaseSampler:
        return self.sampler.build(self.space, offset)

    def build_pruner(self) -> optuna.pruners.BasePruner:
        return self.pruner.build()

    @property
    def objective_name(self) -> str:
        """What a trial's value is, as Optuna and its dashboard name it."""
        if self.objective.metric == "auc":
            return "test success, area under the curve (mean over seeds)"
        return f"test success at epoch {self.objective.epoch} (mean over seeds)"

    def budget(self) -> int:
        """``n_trials``, or the grid's size when that is smaller."""
        if self.sampler.name != "grid":
            return self.n_trials
        return min(self.n_trials, grid_points(self.space))

    def with_speed(self, values: list[tuple[list[str], Any]]) -> StudyDefinition:
        """This study with this machine's speed settings in its runs."""
        check_speed_settings(TaskRunConfig, values)
        run = with_values(self.run, values)
        return validate(StudyDefinition, {**self.model_dump(mode="json"), "run": run})

    def trial_runner(self, home: Home, study_run_id: str, console: Console) -> TrialRunner:
        from workbench.study.trial import TrialRunner  # circular: trial imports this module

        return TrialRunner(self, home, study_run_id, console=console)

    def trial_run(self, params: dict[str, Value], seed: int) -> TaskRunConfig:
        """The task run of one seed of a trial with these sampled values."""
        values = [(key.split("."), value) for key, value in params.items()]
        return validate(TaskRunConfig, with_values({**self.run, "seed": seed}, values))


def grid_points(space: dict[str, Param]) -> int:
    """The points of a grid over ``space`` (a space without float ranges), without listing them."""
    return math.prod(
        param.points() for param in space.values() if not isinstance(param, FloatParam)
    )


def grid_of(space: dict[str, Param]) -> dict[str, list[Value]]:
    """Every value of every parameter, for the grid sampler (a validated grid study has no
    float range and at most MAX_GRID_POINTS points)."""
    return {
        key: list(range(param.low, param.high + 1, param.step))
        if isinstance(param, IntParam)
        else list(param.choices)
        for key, param in space.items()
        if not isinstance(param, FloatParam)
    }


def load_study_definition(name: str, overrides: Sequence[str] = ()) -> StudyDefinition:
    """``studies/NAME.yaml`` (or a YAML path) with dotted overrides, validated."""
    return load_config(StudyDefinition, name, overrides, folder="studies", kind="study")

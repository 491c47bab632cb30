"""One Optuna trial: the task runs of every seed of the study, as a pipeline whose MLflow run is
nested under the study's run, scored by the mean test-success curve over the seeds.

After each epoch that every seed has finished, the seeds' mean test success is reported to the
trial; when the pruner says so, the pipeline is stopped (its task runs keep their checkpoints,
so the same parameters later resume instead of starting over).
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
from rich.console import Console

from workbench.config import load_config
from workbench.home import Home
from workbench.pipeline import run_pipeline, stage_identities, stage_order
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.profile import PipelineConfig, task_run_stage, with_library
from workbench.pipeline.stage import Stage
from workbench.report.curves import SUCCESS, epoch_histories
from workbench.study.definition import StudyDefinition, Value
from workbench.tracking import KIND_TAG, Tracker

TRIAL_KIND = "trial"
HOST_ATTR = "workbench.host"
PID_ATTR = "workbench.pid"
MLFLOW_RUN_ATTR = "workbench.mlflow_run_id"  # a study's or a trial's MLflow run


class TrialFailed(RuntimeError):
    """A task run of the trial failed: the trial is marked FAIL and the worker goes on."""


def trial_stages(
    definition: StudyDefinition, params: Mapping[str, Value]
) -> tuple[list[Stage], list[str]]:
    """All stages of a trial (the skill library's first, where the method needs it) and the
    names of its task runs, one per seed."""
    runs = [definition.trial_run(dict(params), seed) for seed in definition.seeds]
    task_stages = [task_run_stage(run) for run in runs]
    stages = task_stages
    if any(stage.needs for stage in task_stages):
        library = load_config(PipelineConfig, definition.library).skills
        stages = with_library(task_stages, library)
    return stages, [stage.name for stage in task_stages]


class EpochReporter:
    """Collects each seed's test success per epoch; reports the seeds' mean to the trial as
    soon as every seed has reached that epoch. As a pipeline watcher it returns False (stop)
    once the pruner says the trial should be pruned."""

    def __init__(self, trial: optuna.Trial, curves: dict[str, dict[int, float]]) -> None:
        self.trial = trial
        self.curves = curves
        self.means: list[float] = []  # reported, one per epoch every seed has reached
        self.pruned = False

    def __call__(self, stage: str, fields: Mapping[str, Any]) -> bool:
        if stage in self.curves and SUCCESS in fields:
            self.curves[stage][int(fields["step"])] = float(fields[SUCCESS])
        return self.report()

    def report(self) -> bool:
        epoch = len(self.means) + 1  # epochs count from 1, Optuna's steps too
        while not self.pruned and all(epoch in c for c in self.curves.values()):
            self.means.append(float(np.mean([c[epoch] for c in self.curves.values()])))
            self.trial.report(self.means[-1], epoch)
            self.pruned = self.trial.should_prune()
            epoch += 1
        return not self.pruned


def objective_value(definition: StudyDefinition, curve: list[float]) -> float:
    """The definition's objective of a mean test-success curve."""
    if definition.objective.metric == "auc":
        return float(np.mean(curve))
    epoch = definition.objective.epoch
    assert epoch is not None, "an objective at an epoch names it (validated)"
    if epoch > len(curve):
        raise TrialFailed(f"objective needs epoch {epoch}, the runs have {len(curve)} epochs")
    return curve[epoch - 1]


@dataclass
class TrialRunner:
    """What every trial of one worker shares; called by Optuna with each new trial."""

    definition: StudyDefinition
    home: Home
    study_run_id: str
    seed_jobs: int = 1
    console: Console | None = None

    def __call__(self, trial: optuna.Trial) -> float:
        trial.set_user_attr(HOST_ATTR, socket.gethostname())
        trial.set_user_attr(PID_ATTR, os.getpid())
        params = {key: param.suggest(trial, key) for key, param in self.definition.space.items()}
        stages, seed_stages = trial_stages(self.definition, params)
        identities = stage_identities(stage_order(stages))
        tracker = Tracker(self.home.tracking_uri, self.home.artifact_root)
        reporter = EpochReporter(
            trial, {name: self._cached_curve(tracker, identities[name]) for name in seed_stages}
        )
        result = run_pipeline(
            stages,
            home=self.home,
            experiment=self.definition.experiment,
            config={"trial": params, "seeds": self.definition.seeds},
            jobs=self.seed_jobs,
            console=self.console,
            tags={
                KIND_TAG: TRIAL_KIND,
                "optuna.study": self.definition.name,
                "optuna.trial": str(trial.number),
            },
            run_name=f"trial {trial.number}",
            parent_run_id=self.study_run_id,
            watch=reporter,
        )
        trial.set_user_attr(MLFLOW_RUN_ATTR, result.run_id)
        if not result.stopped:
            if not result.ok:
                raise TrialFailed(f"task runs did not complete: {', '.join(result.incomplete)}")
            for name in seed_stages:  # reused stages sent no progress: read their curves
                reporter.curves[name].update(self._cached_curve(tracker, identities[name]))
            reporter.report()
        curve = reporter.means
        for epoch, value in enumerate(curve, start=1):
            tracker.log_metrics(result.run_id, {SUCCESS: value}, epoch)
        if reporter.pruned:
            raise optuna.TrialPruned(f"pruned after epoch {len(curve)}")
        value = objective_value(self.definition, curve)
        tracker.log_metrics(result.run_id, {"objective": value}, step=0)
        return value

    def _cached_curve(self, tracker: Tracker, identity: str) -> dict[int, float]:
        folder = StageFolder(self.home.stages, identity)
        if not folder.is_finished():
            return {}
        return epoch_histories(tracker, folder.manifest()["run_id"])[SUCCESS]

"""A pipeline's task runs spread over workers on many machines, as the trials of a study.

``workbench run-pipeline PROFILE --storage URL`` enqueues one trial per task run (its stage
name as the trial's one parameter) in the study ``pipeline-EXPERIMENT``, runs trials itself,
and waits until every trial has ended; ``workbench worker --study pipeline-EXPERIMENT
--storage URL`` on any other machine runs trials too. A trial runs its task run as a pipeline
(with the skill library's stages before it, built or reused on that machine) nested under the
study's MLflow run, in the profile's experiment, so `workbench report PROFILE` finds every run.
Heartbeats and retries are those of every study (``storage.py``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import optuna
from optuna.trial import TrialState
from pydantic import Field

from workbench.config import StrictModel, check_speed_settings, with_settings
from workbench.methods.herlase.config import LookaheadConfig
from workbench.pipeline import run_pipeline
from workbench.pipeline.profile import PipelineConfig, build_stages, timing_stage, with_library
from workbench.pipeline.report import build_report
from workbench.pipeline.stage import Stage
from workbench.run_config import TaskRunConfig
from workbench.study.trial import MLFLOW_RUN_ATTR, TRIAL_KIND, TrialFailed
from workbench.tracking import KIND_TAG, Tracker

if TYPE_CHECKING:
    from rich.console import Console

    from workbench.home import Home

STAGE_PARAM = "stage"
FINAL_SUCCESS = "final/test_success_rate"


class PipelineRuns(StrictModel):
    """A profile's task runs as a study: one enqueued trial per run."""

    config: PipelineConfig = Field(description="the resolved profile")

    @property
    def name(self) -> str:
        return f"pipeline-{self.config.experiment}"

    @property
    def experiment(self) -> str:
        return self.config.experiment

    storage_attr: ClassVar[str] = "workbench.pipeline"  # the study's user attribute holding it
    rename_hint: ClassVar[str] = "choose another experiment (experiment=...)"
    budget_keys: ClassVar[tuple[str, ...]] = ()

    def task_stages(self) -> dict[str, Stage]:
        """The profile's task runs by name (not the skill library, timing or report stages)."""
        stages = build_stages(self.config)
        return {s.name: s for s in stages if isinstance(s.config, TaskRunConfig)}

    def sampler_for(self, offset: int) -> optuna.samplers.BaseSampler:
        return optuna.samplers.RandomSampler(seed=offset)  # never used: every trial is enqueued

    def build_pruner(self) -> optuna.pruners.BasePruner:
        return optuna.pruners.NopPruner()

    @property
    def objective_name(self) -> str:
        """What a trial's value is, as Optuna and its dashboard name it."""
        return "final test success of the task run"

    def budget(self) -> int:
        return len(self.task_stages())

    def with_speed(self, values: list[tuple[list[str], Any]]) -> PipelineRuns:
        """These runs with this machine's speed settings (the stored profile has the defaults:
        they are no part of its dump)."""
        check_speed_settings(PipelineConfig, values)
        return PipelineRuns(config=with_settings(self.config, values))

    def trial_runner(self, home: Home, study_run_id: str, console: Console) -> StageTrial:
        return StageTrial(self, home, study_run_id, console)


@dataclass
class StageTrial:
    """Runs the task run a trial names; its value is the run's final test success."""

    runs: PipelineRuns
    home: Home
    study_run_id: str
    console: Console | None = None

    def __call__(self, trial: optuna.Trial) -> float:
        stages = self.runs.task_stages()
        name = trial.suggest_categorical(STAGE_PARAM, list(stages))
        result = run_pipeline(
            with_library([stages[name]], self.runs.config.skills),
            home=self.home,
            experiment=self.runs.experiment,
            config={STAGE_PARAM: name},
            console=self.console,
            tags={KIND_TAG: TRIAL_KIND, "optuna.study": self.runs.name},
            run_name=f"{name} (trial {trial.number})",
            parent_run_id=self.study_run_id,
        )
        if not result.ok:
            raise TrialFailed(f"stages did not complete: {', '.join(result.incomplete)}")
        return float(result.outcomes[name].metrics.get(FINAL_SUCCESS, float("nan")))


def enqueue_task_runs(study: optuna.Study, runs: PipelineRuns) -> list[str]:
    """Enqueue a trial for each task run that no trial holds yet; returns their names."""
    held = {t.params.get(STAGE_PARAM) for t in study.get_trials(deepcopy=False)}
    held |= {
        t.system_attrs.get("fixed_params", {}).get(STAGE_PARAM)
        for t in study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
    }
    missing = [name for name in runs.task_stages() if name not in held]
    for name in missing:
        study.enqueue_trial({STAGE_PARAM: name})
    return missing


def wait_for_trials(study: optuna.Study, work: Callable[[], object], poll_s: float = 5.0) -> None:
    """Until no trial waits or runs: run waiting trials here (``work``), else wait for the
    other workers' (failing and retrying those whose heartbeat stopped)."""
    from workbench.study.runner import retry_abandoned_trials  # circular: runner imports this

    while True:
        retry_abandoned_trials(study)
        states = {t.state for t in study.get_trials(deepcopy=False)}
        if TrialState.WAITING in states:
            work()
        elif TrialState.RUNNING in states:
            time.sleep(poll_s)
        else:
            return


def run_on_workers(home: Home, config: PipelineConfig, storage_url: str, jobs: int) -> list[dict]:
    """The pipeline's task runs as trials in ``storage_url``: enqueued, run here in ``jobs``
    processes and by any worker that joins, until all have ended. Returns one row per run, of
    its last trial (a retried run's retry)."""
    from workbench.study.runner import StudyTarget, create_study, run_study  # circular, as above

    runs = PipelineRuns(config=config)
    study = create_study(home, runs, storage_url)
    enqueue_task_runs(study, runs)
    target = StudyTarget(home, storage_url, runs)
    wait_for_trials(study, lambda: run_study(target, jobs))
    finish_here(home, runs, study.user_attrs[MLFLOW_RUN_ATTR])
    latest = {t.params.get(STAGE_PARAM): t for t in study.get_trials(deepcopy=False)}
    return [
        {"stage": name, "state": t.state.name, "trial": t.number, "test success": t.value}
        for name, t in latest.items()
    ]


def finish_here(home: Home, runs: PipelineRuns, study_run_id: str) -> None:
    """After the task runs: the timing table on this machine, then the report from MLflow
    (the runs' outputs are spread over the workers' homes; their curves are all in MLflow),
    written under the home and attached to the study's run."""
    config = runs.config
    if config.timing is not None:
        timing = timing_stage(config.timing, config.section(LookaheadConfig).search)
        run_pipeline(
            with_library([timing], config.skills),
            home=home,
            experiment=config.experiment,
            config={"stage": timing.name},
            run_name="timing",
            parent_run_id=study_run_id,
        )
    if config.report:
        written = build_report(home, config)
        tracker = Tracker(home.tracking_uri, home.artifact_root)
        tracker.log_artifacts(study_run_id, written["report"].parent, "report")

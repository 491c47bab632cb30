"""Running a study: create or join it in its storage, run trials until its budget is spent,
and keep its MLflow run (the parent of every trial's run) and artifacts up to date.

``workbench study run`` creates the study from its definition (or joins it, if the stored
definition is the same) and runs trials in ``--jobs`` local processes; ``workbench worker``
joins a study that exists, reading its definition from the storage, so a machine needs nothing
but the storage URL and the study's name.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import socket
import tempfile
import warnings
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import RetryHeartbeatStaleTrialCallback
from optuna.trial import TrialState
from rich.console import Console

from workbench.errors import WorkbenchInputError
from workbench.files import pid_alive
from workbench.home import Home
from workbench.pipeline.worker import die_with
from workbench.pipeline.worker_pools import WorkerPools, worker_died
from workbench.study.definition import StudyDefinition
from workbench.study.pipeline_runs import PipelineRuns
from workbench.study.storage import (
    HEARTBEAT_INTERVAL_S,
    JOURNAL_FILE,
    MAX_RETRIES,
    describe,
    open_storage,
)
from workbench.study.trial import HOST_ATTR, MLFLOW_RUN_ATTR, PID_ATTR, TrialFailed
from workbench.tracking import KIND_TAG, Tracker, flatten

STUDY_KIND = "study"
FINISHED_STATES = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)

optuna.logging.set_verbosity(optuna.logging.WARNING)

Sweep = StudyDefinition | PipelineRuns
"""What a study's trials run: a definition's search space, or a pipeline's task runs."""

KINDS: tuple[type[StudyDefinition] | type[PipelineRuns], ...] = (StudyDefinition, PipelineRuns)


@dataclass(frozen=True)
class StudyTarget:
    """Everything a worker process needs to open the study itself."""

    home: Home
    storage_url: str | None
    sweep: Sweep
    sampler_offset: int = 0
    heartbeat: int = HEARTBEAT_INTERVAL_S


def create_study(home: Home, sweep: Sweep, storage_url: str | None) -> optuna.Study:
    """Create the study (or find it, if it holds the same definition), with its MLflow run.
    A study of the same name from another definition is an input error."""
    storage = open_storage(home, storage_url)
    study = optuna.create_study(
        study_name=sweep.name, storage=storage, direction="maximize", load_if_exists=True
    )
    with warnings.catch_warnings():  # experimental since Optuna 3.2, and stable in use
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.set_metric_names([sweep.objective_name])
    wanted = sweep.model_dump(mode="json")
    stored = study.user_attrs.get(sweep.storage_attr)
    if stored is None or _meaning(stored, sweep) == _meaning(wanted, sweep):
        study.set_user_attr(sweep.storage_attr, wanted)  # a new budget is taken as it comes
    else:
        key = next(k for k, v in flatten(wanted).items() if flatten(stored).get(k) != v)
        raise WorkbenchInputError(
            f"study '{sweep.name}' in the {describe(storage)} was created from another "
            f"definition (it differs at '{key}'); {sweep.rename_hint} or delete it"
        )
    study_run_id(home, study, sweep)
    return study


def _meaning(dump: dict, sweep: Sweep) -> dict:
    """What a study's trials mean: its definition without its budget."""
    return {key: value for key, value in dump.items() if key not in sweep.budget_keys}


def stored_sweep(home: Home, storage_url: str | None, name: str) -> Sweep:
    """What a study was created from, read from its storage."""
    if storage_url is None and not (home.optuna / JOURNAL_FILE).exists():
        raise WorkbenchInputError(f"no study '{name}' in the journal file; existing: none")
    storage = open_storage(home, storage_url)
    names = [summary.study_name for summary in optuna.get_all_study_summaries(storage)]
    if name not in names:
        raise WorkbenchInputError(
            f"no study '{name}' in the {describe(storage)}; existing: {', '.join(names) or 'none'}"
        )
    attrs = optuna.load_study(study_name=name, storage=storage).user_attrs
    for kind in KINDS:
        if kind.storage_attr in attrs:
            return kind.model_validate(attrs[kind.storage_attr])
    raise WorkbenchInputError(f"study '{name}' was not created by the workbench")


def study_run_id(home: Home, study: optuna.Study, sweep: Sweep) -> str:
    """The study's MLflow run, created on first use (the trials' runs nest under it)."""
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    known = study.user_attrs.get(MLFLOW_RUN_ATTR)
    if known and tracker.run_exists(known):
        return known
    experiment_id = tracker.experiment(sweep.experiment)
    run_id = tracker.start_run(experiment_id, f"study {sweep.name}", tags={KIND_TAG: STUDY_KIND})
    tracker.log_params(run_id, sweep.model_dump(mode="json"))
    tracker.finish(run_id)
    study.set_user_attr(MLFLOW_RUN_ATTR, run_id)
    return run_id


def load(target: StudyTarget) -> optuna.Study:
    """The study, with this worker's sampler and the sweep's pruner."""
    return optuna.load_study(
        study_name=target.sweep.name,
        storage=open_storage(target.home, target.storage_url, target.heartbeat),
        sampler=target.sweep.sampler_for(target.sampler_offset),
        pruner=target.sweep.build_pruner(),
    )


def run_trials(target: StudyTarget, max_trials: int | None = None, quiet: bool = False) -> int:
    """Run trials of the study until its budget is spent (or ``max_trials`` here); returns how
    many this process ran."""
    study = load(target)
    retry_abandoned_trials(study)
    objective = target.sweep.trial_runner(
        target.home, study.user_attrs[MLFLOW_RUN_ATTR], Console(stderr=True, quiet=quiet)
    )
    ran = 0
    while has_work(study, target.sweep) and (max_trials is None or ran < max_trials):
        study.optimize(objective, n_trials=1, catch=(TrialFailed,))
        ran += 1
    return ran


def has_work(study: optuna.Study, sweep: Sweep) -> bool:
    """A retried trial waits, or fewer trials than the budget were started. A trial that
    failed and was retried counts once, through its retry."""
    trials = study.get_trials(deepcopy=False)
    if any(t.state == TrialState.WAITING for t in trials):
        return True
    retried = {n for t in trials for n in RetryHeartbeatStaleTrialCallback.retry_history(t)}
    started = [t for t in trials if t.number not in retried]
    return len(started) < sweep.budget()


def retry_abandoned_trials(study: optuna.Study) -> list[int]:
    """Fail and retry the RUNNING trials whose worker is gone: by heartbeat on an RDB storage,
    by process id on this host otherwise. Returns the failed trials' numbers."""
    optuna.storages.fail_stale_trials(study)
    host = socket.gethostname()
    retry = RetryHeartbeatStaleTrialCallback(MAX_RETRIES)
    failed = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        attrs = trial.user_attrs
        if attrs.get(HOST_ATTR) != host or pid_alive(int(attrs.get(PID_ATTR, 0))):
            continue
        if study._storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL):
            retry(study, study._storage.get_trial(trial._trial_id))
            failed.append(trial.number)
    return failed


def run_study(target: StudyTarget, jobs: int, max_trials: int | None = None) -> int:
    """``jobs`` processes running trials side by side (one: this process); returns the number
    of trials run. Each process is a pool of its own: one killed from outside (SIGKILL, the
    out-of-memory killer) ends its own trial alone, which is failed and retried at once by the
    processes left, or by a fresh one that takes the dead one's place for what was left of its
    share of ``max_trials``."""
    if jobs == 1:
        return run_trials(target, max_trials)
    pools = WorkerPools(jobs, _trial_pool)
    running: dict[Future[int], int | None] = {}  # each process's share of max_trials
    offsets = itertools.count()  # a replacement samples apart from the process it replaces

    def start(share: int | None) -> None:
        offset = next(offsets)
        job = replace(target, sampler_offset=offset)
        running[pools.submit(run_trials, job, share, offset > 0)] = share

    for index in range(jobs):
        start(_share(max_trials, jobs, index))
    ran = 0
    try:
        while running:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                share = running.pop(future)
                dead_pid = pools.release(future)
                if not worker_died(future):
                    ran += future.result()
                    continue
                finished, left = _recover_from_death(target, dead_pid, share)
                ran += finished
                # without a share, the processes left run the retry and the rest themselves
                # (one more would race them for the last trials); else a fresh one is started
                if (left is None and not running) or (left is not None and left > 0):
                    start(left)
    finally:
        pools.shutdown()
    return ran


def _recover_from_death(
    target: StudyTarget, pid: int | None, share: int | None
) -> tuple[int, int | None]:
    """After the trial process ``pid`` died: its running trial failed and retried; returns
    the trials it finished and what is left of its ``share`` (0: nothing to replace it for)."""
    study = load(target)
    lost = retry_abandoned_trials(study)
    finished = trials_run_by(study, pid, exclude=lost)
    retried = f"trial {', '.join(map(str, lost))} is retried" if lost else "no trial was lost"
    Console(stderr=True).print(f"a trial process died (killed by a signal): {retried}")
    if not has_work(study, target.sweep):
        return finished, 0
    return finished, None if share is None else share - finished


def _trial_pool() -> ProcessPoolExecutor:
    return ProcessPoolExecutor(
        1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=die_with,
        initargs=(os.getpid(),),
    )


def trials_run_by(study: optuna.Study, pid: int | None, exclude: Sequence[int] = ()) -> int:
    """How many of the study's trials the process ``pid`` on this host ran to an end, but
    ``exclude`` (a retry waits with the attributes of the trial it retries)."""
    host = socket.gethostname()
    return sum(
        1
        for trial in study.get_trials(deepcopy=False, states=FINISHED_STATES)
        if trial.user_attrs.get(HOST_ATTR) == host
        and trial.user_attrs.get(PID_ATTR) == pid
        and trial.number not in exclude
    )


def _share(total: int | None, jobs: int, index: int) -> int | None:
    return None if total is None else total // jobs + (index < total % jobs)


def study_table(study: optuna.Study) -> list[dict[str, Any]]:
    """One row per trial: number, state, objective, parameters, duration."""
    rows = []
    for trial in study.get_trials(deepcopy=False):
        duration = trial.duration.total_seconds() if trial.duration else None
        rows.append(
            {
                "trial": trial.number,
                "state": trial.state.name,
                "value": trial.value if trial.state == TrialState.COMPLETE else None,
                "last_epoch": trial.last_step,  # reported steps are the epochs, from 1
                **trial.params,
                "seconds": duration,
            }
        )
    return rows


def importances(study: optuna.Study) -> dict[str, float]:
    """fANOVA importances of the parameters, over complete trials (empty when too few)."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len({t.value for t in complete}) < 2:
        return {}
    return dict(optuna.importance.get_param_importances(study))


def log_study_artifacts(home: Home, study: optuna.Study) -> None:
    """The trials' table, the importance and parallel-coordinate plots, as artifacts of the
    study's MLflow run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd
    from optuna.visualization import matplotlib as plots

    tracker = Tracker(home.tracking_uri, home.artifact_root)
    run_id = study.user_attrs[MLFLOW_RUN_ATTR]
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        pd.DataFrame(study_table(study)).to_csv(out / "trials.csv", index=False)
        complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if complete:
            plots.plot_parallel_coordinate(study)
            plt.gcf().savefig(out / "parallel_coordinate.png", dpi=120, bbox_inches="tight")
            plt.close("all")
        if importances(study):
            plots.plot_param_importances(study)
            plt.gcf().savefig(out / "param_importances.png", dpi=120, bbox_inches="tight")
            plt.close("all")
        tracker.log_artifacts(run_id, out, "study")

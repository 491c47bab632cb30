"""Optuna studies through the CLI: trials recorded in Optuna and MLflow, bad search spaces,
pruning that stops the task runs, workers sharing a PostgreSQL study (a pipeline's task runs
spread over them, each run once) and lost workers' trials retried (after the heartbeat grace
period on PostgreSQL).

The PostgreSQL tests use the server that ``.ci/services`` starts (WORKBENCH_TEST_POSTGRES);
they are skipped without it, except under CI, where that is a failure.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import optuna
import pytest
import yaml
from mlflow import MlflowClient
from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID
from optuna.storages import RetryHeartbeatStaleTrialCallback
from optuna.trial import TrialState

from tests.conftest import run_cli
from workbench.config import load_config, parse_override
from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.profile import PipelineConfig
from workbench.study.definition import load_study_definition
from workbench.study.pipeline_runs import PipelineRuns
from workbench.study.storage import JOURNAL_FILE, open_storage
from workbench.study.trial import PID_ATTR
from workbench.tracking import KIND_TAG, STAGE_TAG

TINY_TRAIN = {"episodes_per_epoch": 4, "cycles": 2, "updates_per_cycle": 5, "eval_episodes": 4}
POSTGRES = os.environ.get("WORKBENCH_TEST_POSTGRES")


def tiny_study(folder: Path, name: str = "tiny", epochs: int = 2, **fields) -> Path:
    """A study of HER on Pick and Move at a tiny budget: each trial trains for seconds."""
    definition = {
        "name": name,
        "run": {
            "env": "workbench/PickAndMove-v0",
            "method": "her",
            "train": {"epochs": epochs, **TINY_TRAIN},
        },
        "seeds": [0],
        "space": {
            "train.ddpg.actor_lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True},
            "train.her.replay_k": {"type": "int", "low": 1, "high": 4},
        },
        "sampler": {"name": "random", "seed": 0},
        "pruner": {"name": "none"},
        "n_trials": 2,
        **fields,
    }
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(definition))
    return path


@pytest.mark.slow
def test_a_study_runs_through_the_cli_into_optuna_and_mlflow(home, tmp_path, capsys):
    path = tiny_study(tmp_path)
    code, out, err = run_cli(["--home", str(home.root), "study", "run", str(path)], capsys)
    assert code == 0, err
    assert "ran 2 trial(s)" in err, err

    study = optuna.load_study(study_name="tiny", storage=open_storage(home))
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2
    assert all(0.0 <= t.value <= 1.0 for t in trials)
    assert all(sorted(t.intermediate_values) == [1, 2] for t in trials), "one report per epoch"
    assert len({t.params["train.ddpg.actor_lr"] for t in trials}) == 2

    client = MlflowClient(home.tracking_uri)
    experiment = client.get_experiment_by_name("study-tiny").experiment_id
    runs = client.search_runs([experiment])
    (study_run,) = [r for r in runs if r.data.tags.get(KIND_TAG) == "study"]
    trial_runs = [r for r in runs if r.data.tags.get("optuna.trial") is not None]
    assert sorted(r.data.tags["optuna.trial"] for r in trial_runs) == ["0", "1"]
    for run in trial_runs:
        assert run.data.tags[MLFLOW_PARENT_RUN_ID] == study_run.info.run_id
        trial = trials[int(run.data.tags["optuna.trial"])]
        assert float(run.data.params["trial.train.ddpg.actor_lr"]) == pytest.approx(
            trial.params["train.ddpg.actor_lr"]
        )
        assert run.data.metrics["objective"] == pytest.approx(trial.value)
        curve = client.get_metric_history(run.info.run_id, "test/success_rate")
        assert [m.step for m in curve] == [1, 2], "epochs count from 1"
        (stage,) = [r for r in runs if r.data.tags.get(MLFLOW_PARENT_RUN_ID) == run.info.run_id]
        assert stage.data.tags[STAGE_TAG].startswith("train/workbench/PickAndMove-v0/her/")
    artifacts = {a.path for a in client.list_artifacts(study_run.info.run_id, "study")}
    assert {"study/trials.csv", "study/parallel_coordinate.png"} <= artifacts

    code, out, _ = run_cli(["--home", str(home.root), "study", "show", "tiny", "--json"], capsys)
    assert code == 0
    shown = yaml.safe_load(out)
    assert [row["trial"] for row in shown["trials"]] == [0, 1]
    assert shown["best"]["value"] == max(t.value for t in trials)
    assert [row["value"] for row in shown["trials"]] == [t.value for t in trials]
    assert [row["last_epoch"] for row in shown["trials"]] == [2, 2], "epochs from 1, as run"
    assert study.metric_names == ["test success, area under the curve (mean over seeds)"]

    # the budget is spent: a second invocation runs nothing; a larger budget runs the rest;
    # another definition is refused
    code, _, err = run_cli(["--home", str(home.root), "study", "run", str(path)], capsys)
    assert code == 0 and "ran 0 trial(s)" in err
    code, _, err = run_cli(
        ["--home", str(home.root), "study", "run", str(path), "n_trials=3"], capsys
    )
    assert code == 0 and "ran 1 trial(s)" in err
    code, _, err = run_cli(
        ["--home", str(home.root), "study", "run", str(path), "n_trials=3"]
        + ["run.train.env_stepping=processes"],
        capsys,
    )
    assert code == 0 and "ran 0 trial(s)" in err, "a speed setting is no other definition"
    code, _, err = run_cli(
        ["--home", str(home.root), "study", "run", str(path), "seeds=[0,1]"], capsys
    )
    assert code == 2
    assert "study 'tiny' in the journal file was created from another definition" in err
    assert "differs at 'seeds'" in err


def test_a_worker_runs_the_stored_runs_with_its_own_speed_settings(tmp_path):
    """A study's storage holds no speed setting (they are no part of a run's identity, so no
    part of its dump): `workbench worker --speed KEY=VALUE` sets them for the trials it runs,
    leaves every identity as it was, and refuses a key that is part of one."""
    config = load_config(PipelineConfig, "smoke", ["train.env_stepping=processes"])
    stored = PipelineRuns.model_validate(PipelineRuns(config=config).model_dump(mode="json"))
    assert stored.config.train.env_stepping == "serial", "the storage lost the setting"
    here = stored.with_speed([parse_override("train.env_stepping=processes")])
    runs = [stage.config for stage in here.task_stages().values()]
    assert runs and all(run.train.env_stepping == "processes" for run in runs)
    dumps = {name: stage.config_dict() for name, stage in stored.task_stages().items()}
    assert {name: stage.config_dict() for name, stage in here.task_stages().items()} == dumps
    with pytest.raises(WorkbenchInputError, match=r"'train\.epochs' is part of a run's identity"):
        stored.with_speed([parse_override("train.epochs=3")])
    with pytest.raises(WorkbenchInputError, match=r"'lookahead\.search\.device'.*allowed: cpu"):
        stored.with_speed([parse_override("lookahead.search.device=cuda:7")])

    study = load_study_definition(str(tiny_study(tmp_path)))
    fast = study.with_speed([parse_override("train.env_stepping=processes")])
    assert fast.trial_run({}, seed=0).train.env_stepping == "processes"
    assert study.trial_run({}, seed=0).train.env_stepping == "serial"
    assert fast.model_dump(mode="json") == study.model_dump(mode="json"), "stored as it was"
    written = load_study_definition(str(tiny_study(tmp_path)), ["run.train.env_stepping=processes"])
    assert written.trial_run({}, seed=0).train.env_stepping == "processes", "kept here"
    assert written.model_dump(mode="json") == study.model_dump(mode="json"), "not in the storage"


@pytest.mark.parametrize(
    ("space", "message"),
    [
        (
            {"lookahead.search.branching_factr": {"type": "int", "low": 2, "high": 5}},
            "space 'lookahead.search.branching_factr' = 2: unknown key "
            "'lookahead.search.branching_factr'; allowed: branching_factor, max_height",
        ),
        (
            {"lookahead.search.branching_factor": {"type": "int", "low": 0, "high": 5}},
            "space 'lookahead.search.branching_factor' = 0: invalid value for "
            "'lookahead.search.branching_factor': 0 (input should be greater than or equal to 1)",
        ),
        (
            {"lookahead.search.max_height": {"type": "int", "low": 4, "high": 1}},
            "space 'lookahead.search.max_height': `low <= high` must hold, but got (low=4, high=1)",
        ),
        (
            {
                "lookahead.search.max_height": {
                    "type": "int",
                    "low": 1,
                    "high": 4,
                    "log": True,
                    "step": 2,
                }
            },
            "space 'lookahead.search.max_height': Samplers and other components in Optuna only "
            "accept step is 1 when `log` argument is True",
        ),
        (
            {"skill_set": {"type": "categorical", "choices": ["K1", "K4"]}},
            "space 'skill_set' = 'K4': invalid value for 'skill_set': 'K4'",
        ),
        (
            {"train.ddpg.actor_lr": {"type": "floot", "low": 1e-4, "high": 1e-2}},
            "invalid section 'space.train.ddpg.actor_lr': input tag 'floot' found using 'type' "
            "does not match any of the expected tags: 'int', 'float', 'categorical'",
        ),
    ],
)
def test_a_bad_search_space_is_rejected_with_its_key_and_reason(
    home, tmp_path, capsys, space, message
):
    herlase = {"env": "workbench/PickAndMove-v0", "method": "herlase"}
    path = tiny_study(tmp_path, space=space, run=herlase)
    code, _, err = run_cli(["--home", str(home.root), "study", "run", str(path)], capsys)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not home.root.exists(), "nothing is written before the definition is valid"


def test_a_grid_too_large_to_list_is_refused_before_any_work(home, tmp_path, capsys):
    space = {
        "train.epochs": {"type": "int", "low": 1, "high": 100_000},
        "train.her.replay_k": {"type": "int", "low": 1, "high": 4},
    }
    path = tiny_study(tmp_path, space=space, sampler={"name": "grid", "seed": 0})
    code, _, err = run_cli(["--home", str(home.root), "study", "run", str(path)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "the grid has 400,000 points; at most 100,000" in err
    assert not home.root.exists()


@pytest.mark.slow
def test_a_pruned_trial_stops_its_task_runs_at_the_next_epoch(home, tmp_path, capsys):
    """A threshold pruner no untrained policy can pass: after the warm-up epoch the trial is
    pruned, and its task run stops instead of training its remaining epochs."""
    pruner = {"name": "threshold", "lower": 0.99, "warmup_epochs": 1}
    path = tiny_study(tmp_path, epochs=6, n_trials=1, pruner=pruner)
    code, _, err = run_cli(["--home", str(home.root), "study", "run", str(path)], capsys)
    assert code == 0, err

    (trial,) = optuna.load_study(study_name="tiny", storage=open_storage(home)).get_trials()
    assert trial.state == TrialState.PRUNED
    assert sorted(trial.intermediate_values) == [1, 2]
    client = MlflowClient(home.tracking_uri)
    experiment = client.get_experiment_by_name("study-tiny").experiment_id
    (stage,) = [r for r in client.search_runs([experiment]) if STAGE_TAG in r.data.tags]
    assert stage.info.status == "KILLED"
    logged = client.get_metric_history(stage.info.run_id, "test/success_rate")
    assert [m.step for m in logged] == [1, 2], "stopped before logging a third epoch"


needs_postgres = pytest.mark.skipif(
    not POSTGRES and not os.environ.get("CI"),
    reason="WORKBENCH_TEST_POSTGRES is not set (source .ci/services to start PostgreSQL)",
)


def _storage_url() -> str:
    assert POSTGRES, "CI must provide PostgreSQL: .ci/run sources .ci/services"
    return POSTGRES


def _workbench(home: Path, *args: str, tracking: str | None) -> subprocess.Popen:
    """A `workbench` process of its own, as on another machine: its own home (stage cache),
    and the MLflow store ``tracking`` when given (shared by all), else its home's."""
    env = dict(os.environ)
    if tracking:
        env["MLFLOW_TRACKING_URI"] = tracking
    return subprocess.Popen(
        [sys.executable, "-m", "workbench", "--home", str(home), *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _create(home: Path, definition: Path, storage: str | None, tracking: str | None) -> str:
    """Create the study without running a trial; its MLflow experiment keeps its artifacts
    beside the shared store. Returns the study's name."""
    from workbench.study.definition import load_study_definition
    from workbench.study.runner import create_study

    loaded = load_study_definition(str(definition))
    if tracking:
        folder = home.parent / "artifacts"
        MlflowClient(tracking).create_experiment(loaded.experiment, folder.as_uri())
        os.environ["MLFLOW_TRACKING_URI"] = tracking
    try:
        create_study(Home.resolve(home), loaded, storage)
    finally:
        os.environ.pop("MLFLOW_TRACKING_URI", None)
    return loaded.name


def _wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.5)


@pytest.mark.slow
@pytest.mark.parametrize(
    "backend",
    ["journal", pytest.param("postgres", marks=[pytest.mark.services, needs_postgres])],
)
def test_a_worker_killed_with_sigkill_leaves_its_trial_to_be_retried(tmp_path, backend):
    """Kill a worker mid-trial; the next worker fails that trial (after the heartbeat grace
    period on PostgreSQL, at once on a local journal whose worker process is gone), retries it
    with the same parameters, and its task run resumes from its checkpoint."""
    storage = _storage_url() if backend == "postgres" else None
    definition = tiny_study(tmp_path, name=f"killed-{uuid.uuid4().hex[:8]}", epochs=8, n_trials=1)
    home = tmp_path / "home"  # both workers': the journal lives in it, and the checkpoint
    name = _create(home, definition, storage, tracking=None)
    storage_args = ["--storage", storage, "--heartbeat", "1"] if storage else []

    first = _workbench(home, "worker", "--study", name, *storage_args, tracking=None)
    checkpoints = home / "stages"
    _wait_for(lambda: any(checkpoints.glob("*.partial/checkpoint/state.pt")), 300, "an epoch")
    first.send_signal(signal.SIGKILL)
    first.wait()
    study_storage = open_storage(Home.resolve(home), storage)
    (killed,) = optuna.load_study(study_name=name, storage=study_storage).get_trials()
    assert killed.state == TrialState.RUNNING, "nobody has noticed yet"
    if storage:
        time.sleep(5)  # the grace period: 4 heartbeats of 1 s

    second = _workbench(home, "worker", "--study", name, *storage_args, tracking=None)
    _, err = second.communicate(timeout=600)
    assert second.returncode == 0, err
    assert "worker ran 1 trial(s)" in err
    failed, retried = optuna.load_study(study_name=name, storage=study_storage).get_trials()
    assert failed.state == TrialState.FAIL
    assert retried.state == TrialState.COMPLETE, err
    assert RetryHeartbeatStaleTrialCallback.retried_trial_number(retried) == failed.number
    assert retried.params == failed.params
    assert "resuming from checkpoint" in err


@pytest.mark.slow
def test_a_killed_trial_process_ends_its_own_trial_alone(tmp_path):
    """`study run --jobs 2`, one of its two trial processes SIGKILLed mid-trial: the other's
    trial runs to its end, the killed trial is failed and retried with its parameters by a
    fresh process, and the study spends its budget with exit status 0."""
    definition = tiny_study(tmp_path, name="half-killed", epochs=8, n_trials=2)
    home = tmp_path / "home"
    study_run = _workbench(home, "study", "run", str(definition), "--jobs", "2", tracking=None)
    _wait_for(lambda: (home / "optuna" / JOURNAL_FILE).exists(), 120, "the study's journal")
    storage = open_storage(Home.resolve(home), None)

    def running() -> list[optuna.trial.FrozenTrial]:
        trials = optuna.load_study(study_name="half-killed", storage=storage).get_trials()
        return [t for t in trials if t.state == TrialState.RUNNING and PID_ATTR in t.user_attrs]

    checkpoints = home / "stages"
    _wait_for(
        lambda: len(running()) == 2 and any(checkpoints.glob("*.partial/checkpoint/state.pt")),
        300,
        "two trials running, one past its first epoch",
    )
    killed = min(running(), key=lambda t: t.number)
    os.kill(killed.user_attrs[PID_ATTR], signal.SIGKILL)
    _, err = study_run.communicate(timeout=600)

    assert study_run.returncode == 0, err
    assert f"a trial process died (killed by a signal): trial {killed.number} is retried" in err
    assert "ran 2 trial(s)" in err, err
    trials = {
        t.number: t
        for t in optuna.load_study(study_name="half-killed", storage=storage).get_trials()
    }
    assert trials[killed.number].state == TrialState.FAIL
    (survivor,) = [t for n, t in trials.items() if n < 2 and n != killed.number]
    assert survivor.state == TrialState.COMPLETE
    assert sorted(survivor.intermediate_values) == list(range(1, 9)), "it ran on to its end"
    (retried,) = [t for t in trials.values() if t.number >= 2]
    assert retried.state == TrialState.COMPLETE, err
    assert RetryHeartbeatStaleTrialCallback.retried_trial_number(retried) == killed.number
    assert retried.params == killed.params


@pytest.mark.services
@needs_postgres
def test_a_pipelines_task_runs_spread_over_workers(tmp_path):
    """`run-pipeline --storage` enqueues the task runs; a worker on another machine (home)
    takes some; every run ends once, in the profile's experiment, where the report finds it."""
    storage = _storage_url()
    experiment = f"spread-{uuid.uuid4().hex[:8]}"
    tracking = f"sqlite:///{tmp_path / 'mlflow.db'}"
    MlflowClient(tracking).create_experiment(experiment, (tmp_path / "artifacts").as_uri())
    overrides = [f"experiment={experiment}", "methods=[her]", "seeds=[0,1,2]", "timing=null"]
    overrides.append("experiments={}")  # the task runs of the main grid only
    pipeline = _workbench(
        tmp_path / "machine0",
        "run-pipeline",
        "smoke",
        *overrides,
        "--storage",
        storage,
        tracking=tracking,
    )
    study_name = f"pipeline-{experiment}"
    _wait_for(
        lambda: study_name in [s.study_name for s in optuna.get_all_study_summaries(storage)],
        120,
        "the pipeline's study",
    )
    worker = _workbench(
        tmp_path / "machine1",
        "worker",
        "--study",
        study_name,
        "--storage",
        storage,
        tracking=tracking,
    )
    _, worker_err = worker.communicate(timeout=600)
    _, pipeline_err = pipeline.communicate(timeout=600)
    assert (pipeline.returncode, worker.returncode) == (0, 0), pipeline_err + worker_err
    assert int(worker_err.split("worker ran ")[1].split()[0]) >= 1

    trials = optuna.load_study(study_name=study_name, storage=storage).get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 3
    stages = sorted(t.params["stage"] for t in trials)
    assert stages == [f"train/workbench/PickAndMove-v0/her/seed{seed}" for seed in range(3)]
    client = MlflowClient(tracking)
    runs = client.search_runs([client.get_experiment_by_name(experiment).experiment_id])
    finished = sorted(r.data.tags[STAGE_TAG] for r in runs if STAGE_TAG in r.data.tags)
    assert finished == stages, "each task run ran once, in the profile's experiment"
    (study_run,) = [r for r in runs if r.data.tags.get(KIND_TAG) == "study"]
    reported = {a.path for a in client.list_artifacts(study_run.info.run_id, "report")}
    assert "report/success.png" in reported, "the report from MLflow, on the study's run"

"""``workbench study run|show`` and ``workbench worker``."""

from __future__ import annotations

import json
import os

import typer
from rich.console import Console
from rich.table import Table

from workbench.config import parse_override
from workbench.errors import MAX_JOBS
from workbench.study.storage import HEARTBEAT_INTERVAL_S
from workbench.terminal import cell_text, table_console

study_app = typer.Typer(
    rich_markup_mode="markdown",
    help="Optuna studies over task runs (studies/NAME.yaml): branching factor, skill sets, "
    "model error, tuning. Stored in the home's journal file, or in a shared database that "
    "`workbench worker` processes on other machines join.",
)

HEARTBEAT_HELP = (
    "seconds between a running trial's heartbeats on an RDB storage; a trial silent for "
    "4 times as long is failed and retried"
)
STORAGE_HELP = (
    "RDB URL shared by workers on many machines, e.g. postgresql://user:pw@host/db "
    "(default: a journal file under the home)"
)


@study_app.command("run")
def study_run_command(
    ctx: typer.Context,
    name: str = typer.Argument(..., help="study definition (studies/NAME.yaml) or YAML path"),
    overrides: list[str] | None = typer.Argument(
        None,
        help="dotted overrides, e.g. n_trials=8 seeds=[0,1] run.train.epochs=5",
        show_default=False,
    ),
    storage: str | None = typer.Option(None, "--storage", help=STORAGE_HELP),
    n_trials: int | None = typer.Option(
        None, "--n-trials", min=1, help="trials to run here (default: until the budget is spent)"
    ),
    jobs: int = typer.Option(
        1, "--jobs", "-j", min=1, max=MAX_JOBS, help="trials run side by side here"
    ),
    heartbeat: int = typer.Option(HEARTBEAT_INTERVAL_S, "--heartbeat", min=1, help=HEARTBEAT_HELP),
) -> None:
    """Create the study (or join it, if it holds the same definition) and run its trials."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.study.definition import load_study_definition
    from workbench.study.runner import StudyTarget, create_study, load, log_study_artifacts
    from workbench.study.runner import run_study as run

    definition = load_study_definition(name, overrides or [])
    create_study(ctx.obj, definition, storage)
    target = StudyTarget(ctx.obj, storage, definition, heartbeat=heartbeat)
    ran = run(target, jobs, n_trials)
    study = load(target)
    log_study_artifacts(ctx.obj, study)
    Console(stderr=True).print(f"ran {ran} trial(s) of study '{definition.name}'")
    _print_study(study, as_json=False)


@study_app.command("show")
def study_show_command(
    ctx: typer.Context,
    name: str = typer.Argument(..., help="the study's name"),
    storage: str | None = typer.Option(None, "--storage", help=STORAGE_HELP),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Trials, the best trial and the parameters' importances."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.study.runner import StudyTarget, load, stored_sweep

    sweep = stored_sweep(ctx.obj, storage, name)
    _print_study(load(StudyTarget(ctx.obj, storage, sweep)), as_json)


def worker_command(
    ctx: typer.Context,
    study: str = typer.Option(..., "--study", help="name of a study created by `study run`"),
    storage: str | None = typer.Option(None, "--storage", help=STORAGE_HELP),
    n_trials: int | None = typer.Option(
        None, "--n-trials", min=1, help="trials to run here (default: until the budget is spent)"
    ),
    heartbeat: int = typer.Option(HEARTBEAT_INTERVAL_S, "--heartbeat", min=1, help=HEARTBEAT_HELP),
    speed: list[str] | None = typer.Option(
        None,
        "--speed",
        help="KEY=VALUE, a setting of this machine's runs that is no part of their identity "
        "(e.g. lookahead.search.device=cuda, train.env_stepping=threads); repeatable",
        show_default=False,
    ),
) -> None:
    """Join a running study (its definition is read from the storage) and run its trials
    until its budget is spent: a study's, or a pipeline's task runs (`run-pipeline
    --storage`). Runs on any machine that reaches the storage; share the MLflow store too
    (MLFLOW_TRACKING_URI) to see every trial in one place."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.study.runner import (
        StudyTarget,
        load,
        log_study_artifacts,
        run_trials,
        stored_sweep,
    )

    settings = [parse_override(text) for text in speed or []]
    sweep = stored_sweep(ctx.obj, storage, study).with_speed(settings)
    target = StudyTarget(ctx.obj, storage, sweep, os.getpid(), heartbeat)
    ran = run_trials(target, n_trials)
    log_study_artifacts(ctx.obj, load(target))
    Console(stderr=True).print(f"worker ran {ran} trial(s) of study '{study}'")


def _print_study(study, as_json: bool) -> None:
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.study.runner import importances, study_table

    rows = study_table(study)
    complete = [row for row in rows if row["state"] == "COMPLETE"]
    best = max(complete, key=lambda row: row["value"]) if complete else None
    found = importances(study)
    if as_json:
        print(json.dumps({"trials": rows, "best": best, "importances": found}))
        return
    console = table_console()
    columns = list(dict.fromkeys(key for row in rows for key in row))
    short = [key.rsplit(".", 1)[-1] for key in columns]
    headers = short if len(set(short)) == len(short) else columns
    table = Table(*headers, title=f"study {study.study_name}: {len(rows)} trial(s)")
    for row in rows:
        table.add_row(*(cell_text(row.get(key)) for key in columns))
    console.print(table)
    if best is not None:
        console.print(f"best: trial {best['trial']}, value {best['value']:.3f}")
    if found:
        console.print(
            "importances: " + ", ".join(f"{key} {value:.2f}" for key, value in found.items())
        )

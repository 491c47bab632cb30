"""The ``workbench`` command line.

Every command validates all of its input before it starts any work; a problem is reported as one
line on stderr with exit status 2, and nothing is written to MLflow.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from workbench.errors import WorkbenchInputError
from workbench.home import HOME_ENV, Home

app = typer.Typer(
    name="workbench",
    help="Look-ahead exploration over learned skill dynamics (Agarwal et al., CoRL 2018): "
    "skills, skill models, task training of every method, figures, all tracked in MLflow.",
    invoke_without_command=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

OVERRIDES_HELP = "dotted overrides, e.g. train.epochs=5 train.ddpg.actor_lr=1e-3 seeds=[0,1]"


@app.callback()
def _root(
    ctx: typer.Context,
    home: Path | None = typer.Option(
        None,
        "--home",
        envvar=HOME_ENV,
        help="folder holding everything the workbench writes (MLflow store, stage cache, "
        "Optuna storage); MLFLOW_TRACKING_URI, when set, overrides the MLflow store",
        show_default="./workbench-home",
    ),
) -> None:
    ctx.obj = Home.resolve(home)
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


@app.command("run-pipeline")
def run_pipeline_command(
    ctx: typer.Context,
    profile: str = typer.Argument(..., help="profile name (pipelines/NAME.yaml) or YAML path"),
    overrides: list[str] | None = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
    jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="stages run in parallel"),
    dry_run: bool = typer.Option(
        False, "--dry-run", help="print the resolved config and the stage plan, run nothing"
    ),
) -> None:
    """Run a profile's stage graph: finished stages are reused, interrupted ones resumed."""
    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig, build_stages

    config = load_config(PipelineConfig, profile, overrides or [])
    _run_stages(
        ctx.obj,
        config.experiment,
        config.model_dump(mode="json"),
        build_stages(config),
        jobs,
        dry_run,
    )


@app.command("train")
def train_command(
    ctx: typer.Context,
    env: str = typer.Option(..., "--env", help="goal-env id, e.g. FetchReach-v4"),
    method: str = typer.Option("her", "--method", help="exploration / learning method"),
    epochs: int | None = typer.Option(None, "--epochs", min=1, help="training epochs"),
    seed: int = typer.Option(0, "--seed", min=0, help="random seed"),
    experiment: str = typer.Option("train", "--experiment", help="MLflow experiment"),
    overrides: list[str] | None = typer.Argument(
        None,
        help="dotted overrides of the training config, e.g. ddpg.actor_lr=1e-3 "
        "her.strategy=future her.replay_k=4",
        show_default=False,
    ),
) -> None:
    """Train one method on one env as a single pipeline stage (reused once it finished)."""
    from workbench.config import apply_overrides, validate
    from workbench.pipeline.profile import TaskRunConfig, task_run_stage

    train = apply_overrides({} if epochs is None else {"epochs": epochs}, overrides or [])
    config = validate(TaskRunConfig, {"env": env, "method": method, "seed": seed, "train": train})
    stage = task_run_stage(config)
    _run_stages(ctx.obj, experiment, config.model_dump(mode="json"), [stage], 1, False)


bench_app = typer.Typer(help="Benchmarks a user can rerun; each prints the machine it ran on.")
app.add_typer(bench_app, name="bench")


@bench_app.command("train")
def bench_train_command(
    env: list[str] | None = typer.Option(
        None, "--env", help="env id (repeatable)", show_default="FetchPickAndPlace-v4"
    ),
    steps: int = typer.Option(2000, "--steps", min=100, help="timed env steps per learner"),
    repeats: int = typer.Option(3, "--repeats", min=1, help="alternating measurements, median"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Env steps per second with one update per step, ours against SB3 when it is installed."""
    import json

    from workbench.bench.machine import machine_info
    from workbench.bench.train_speed import bench_train
    from workbench.envs.registry import check_env_id

    env_ids = env or ["FetchPickAndPlace-v4"]
    for env_id in env_ids:
        _check(check_env_id, env_id, "--env")
    report = {
        "machine": machine_info(),
        "steps": steps,
        "repeats": repeats,
        "envs": bench_train(env_ids, steps, repeats),
    }
    if as_json:
        print(json.dumps(report))
        return
    table = Table("env", "ours (steps/s)", "SB3 (steps/s)", "ratio", title="bench train")
    for env_id, row in report["envs"].items():
        table.add_row(
            env_id,
            str(row["env_steps_per_s"]),
            str(row.get("sb3_env_steps_per_s", "not installed")),
            str(row.get("ratio", "")),
        )
    console = Console()
    console.print(table)
    console.print(report["machine"])


@bench_app.command("envs")
def bench_envs_command(
    env: list[str] | None = typer.Option(
        None, "--env", help="env id (repeatable)", show_default="every workbench/ env"
    ),
    steps: int = typer.Option(2000, "--steps", min=50, help="timed env steps per measurement"),
    episodes: int = typer.Option(200, "--episodes", min=1, help="scripted episodes per env"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Env steps/s (one process and all cores) against the physics limit; scripted success."""
    import json

    from workbench.bench.env_speed import bench_envs
    from workbench.bench.machine import machine_info
    from workbench.envs.registry import WORKBENCH_ENVS, check_env_id

    env_ids = env or list(WORKBENCH_ENVS)
    for env_id in env_ids:
        _check(check_env_id, env_id, "--env")
    report = {
        "machine": machine_info(),
        "steps": steps,
        "episodes": episodes,
        "envs": bench_envs(env_ids, steps, episodes),
    }
    if as_json:
        print(json.dumps(report))
        return
    table = Table(
        "env", "steps/s", "all cores", "physics limit", "fraction", "scripted", title="bench envs"
    )
    for env_id, row in report["envs"].items():
        table.add_row(
            row.get("env", env_id),
            str(row["steps_per_s"]),
            str(row.get("steps_per_s_parallel", "")),
            str(row["physics_limit_steps_per_s"]),
            str(row.get("fraction_of_limit", "")),
            str(row.get("scripted_success", "")),
        )
    console = Console()
    console.print(table)
    console.print(report["machine"])


@bench_app.command("learn")
def bench_learn_command(
    env: str = typer.Option("FetchPush-v4", "--env", help="goal-env id"),
    epochs: int = typer.Option(20, "--epochs", min=1, help="training epochs"),
    seed: int = typer.Option(0, "--seed", min=0, help="random seed"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object at the end"),
    overrides: list[str] | None = typer.Argument(
        None, help="dotted overrides of the training config", show_default=False
    ),
) -> None:
    """Test success per epoch of DDPG + HER (no caching, no tracking)."""
    import json

    from workbench.bench.learn import bench_learn
    from workbench.bench.machine import machine_info
    from workbench.config import apply_overrides, validate
    from workbench.pipeline.profile import TaskRunConfig

    train = apply_overrides({"epochs": epochs}, overrides or [])
    run = validate(TaskRunConfig, {"env": env, "seed": seed, "train": train})
    console = Console(stderr=as_json)
    curve: list[float] = []

    def on_epoch(epoch: int, metrics: dict[str, float]) -> None:
        curve.append(metrics["test/success_rate"])
        console.print(
            f"epoch {epoch + 1:>3}/{epochs}  test success {metrics['test/success_rate']:.2f}  "
            f"train success {metrics['train/success_rate']:.2f}  "
            f"env steps {int(metrics['env_steps'])}  wall {metrics['time/wall_s']:.0f}s"
        )

    summary = bench_learn(run, on_epoch)
    report = {
        "machine": machine_info(),
        "env": env,
        "seed": seed,
        "config": run.train.model_dump(mode="json"),
        "test_success": curve,
        **summary,
    }
    if as_json:
        print(json.dumps(report))
    else:
        console.print(report["machine"])


def _check(check: Any, value: str, option: str) -> None:
    try:
        check(value)
    except ValueError as error:
        raise WorkbenchInputError(f"invalid value for '{option}': {value!r} ({error})") from None


def _run_stages(
    home: Home, experiment: str, config: dict[str, Any], stages: list, jobs: int, dry_run: bool
) -> None:
    from workbench.pipeline import run_pipeline, stage_identities, stage_order

    console = Console(stderr=True)
    identities = stage_identities(stage_order(stages))
    if dry_run:
        import yaml

        console.print(yaml.safe_dump(config, sort_keys=False))
        plan = Table("stage", "identity", "cached", title=f"{len(stages)} stage(s)")
        for stage in stages:
            cached = (home.stages / identities[stage.name] / "manifest.json").is_file()
            plan.add_row(stage.name, identities[stage.name], "yes" if cached else "no")
        console.print(plan)
        return
    result = run_pipeline(
        stages, home=home, experiment=experiment, config=config, jobs=jobs, console=console
    )
    summary = Table("stage", "status", "test success", "time", "run id", title="pipeline")
    for name, outcome in result.outcomes.items():
        success = outcome.metrics.get("final/test_success_rate")
        summary.add_row(
            name,
            outcome.status,
            "" if success is None else f"{success:.2f}",
            f"{outcome.seconds:.0f}s" if outcome.status == "finished" else "",
            outcome.run_id or "",
        )
    console.print(summary)
    console.print(f"MLflow: {home.tracking_uri}  parent run {result.run_id}")
    if not result.ok:
        raise typer.Exit(1)


def main(argv: list[str] | None = None) -> None:
    """Console entry point: usage and input errors become one line and exit status 2."""
    try:
        code = app(args=argv, prog_name="workbench", standalone_mode=False)
    except typer.Abort:
        sys.exit(130)
    except typer.TyperException as error:  # usage errors (exit 2) and other CLI errors
        _fail(error.format_message(), getattr(error, "exit_code", 1))
    except WorkbenchInputError as error:
        _fail(str(error))
    sys.exit(code if isinstance(code, int) else 0)


def _fail(message: str, code: int = 2) -> None:
    print(f"workbench: error: {' '.join(message.split())}", file=sys.stderr)
    sys.exit(code)

"""The ``workbench`` command line.

Every command validates all of its input before it starts any work; a problem is reported as one
line on stderr with exit status 2, and nothing is written to MLflow.
"""

from __future__ import annotations

import errno
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console
from rich.table import Table

from workbench.bench.commands import bench_app, env_kwarg_option
from workbench.errors import MAX_JOBS, MAX_UNPACKED_MIB, WorkbenchInputError, cut, first_line
from workbench.home import HOME_ENV, Home
from workbench.method_names import Method
from workbench.study.cli import study_app, worker_command
from workbench.terminal import cell_text, table_console

if TYPE_CHECKING:
    from workbench.pipeline.stage import Stage

app = typer.Typer(
    name="workbench",
    help="Look-ahead exploration over learned skill dynamics (Agarwal et al., CoRL 2018): "
    "skills, skill models, task training of every method, figures, all tracked in MLflow.",
    invoke_without_command=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)

app.add_typer(bench_app, name="bench")
skills_app = typer.Typer(
    rich_markup_mode="markdown",
    help="The skill library of a profile: train the skills, record their outcomes, fit their "
    "successor and success models, report the models' held-out scores.",
)
app.add_typer(skills_app, name="skills")
runs_app = typer.Typer(
    rich_markup_mode="markdown",
    help="Finished task runs as one file: exported from the home that ran them, imported with "
    "their MLflow runs into another, so that a campaign on several machines ends in one home.",
)
app.add_typer(runs_app, name="runs")
app.add_typer(study_app, name="study")

OVERRIDES_HELP = "dotted overrides, e.g. train.epochs=5 train.ddpg.actor_lr=1e-3 seeds=[0,1]"


@app.callback()
def _root(
    ctx: typer.Context,
    home: str | None = typer.Option(
        None,
        "--home",
        envvar=HOME_ENV,
        help="folder holding everything the workbench writes (MLflow store, stage cache, "
        "Optuna storage); MLFLOW_TRACKING_URI, when set, overrides the MLflow store",
        show_default="./workbench-home",
    ),
    version: bool = typer.Option(
        False, "--version", is_eager=True, help="print the workbench's version and exit"
    ),
) -> None:
    if version:
        from workbench import __version__

        typer.echo(f"workbench {__version__}")
        raise typer.Exit(0)
    ctx.obj = Home.resolve(home)
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


@app.command("run-pipeline")
def run_pipeline_command(
    ctx: typer.Context,
    profile: str = typer.Argument(..., help="profile name (pipelines/NAME.yaml) or YAML path"),
    overrides: list[str] | None = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
    jobs: int = typer.Option(1, "--jobs", "-j", min=1, max=MAX_JOBS, help="stages run in parallel"),
    dry_run: bool = typer.Option(False, "--dry-run", help="print the stage plan, run nothing"),
    show_config: bool = typer.Option(
        False, "--show-config", help="print the resolved config (YAML) first"
    ),
    storage: str | None = typer.Option(
        None,
        "--storage",
        help="spread the task runs over `workbench worker --study pipeline-EXPERIMENT` "
        "processes sharing this database URL (e.g. postgresql://user:pw@host/db)",
    ),
    ray_address: str | None = typer.Option(
        None,
        "--ray",
        help="run the stages as tasks on the Ray cluster at this address (HOST:PORT, or auto: "
        "RAY_ADDRESS or the one started here); needs pip install -e '.[ray]' (docs/cluster.md)",
    ),
) -> None:
    """Run a profile's stage graph: finished stages are reused, interrupted ones resumed."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig, build_stages

    config = load_config(PipelineConfig, profile, overrides or [])
    if storage is not None and not dry_run:
        from workbench.study.pipeline_runs import run_on_workers

        rows = run_on_workers(ctx.obj, config, storage, jobs)
        table = Table(*rows[0], title=f"task runs of {config.experiment} (all workers)")
        for row in rows:
            table.add_row(*(cell_text(value) for value in row.values()))
        Console(stderr=True).print(table)
        if any(row["state"] != "COMPLETE" for row in rows):
            raise typer.Exit(1)
        return
    if ray_address is not None and storage is not None:
        raise WorkbenchInputError("--ray and --storage are two ways to spread the runs: give one")
    _run_stages(
        ctx.obj,
        config.experiment,
        config.model_dump(mode="json"),
        build_stages(config),
        jobs,
        dry_run,
        ray_address,
        show_config,
    )


@app.command("config")
def config_command(
    profile: str = typer.Argument(..., help="profile name (pipelines/NAME.yaml) or YAML path"),
    overrides: list[str] | None = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
    keys: bool = typer.Option(
        False, "--keys", help="every key with its type, value, default and description"
    ),
) -> None:
    """Print a profile's resolved config as YAML (the overrides applied), or list its keys."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    import yaml

    from workbench.config import describe_keys, load_config
    from workbench.pipeline.profile import PipelineConfig

    config = load_config(PipelineConfig, profile, overrides or [])
    dumped = config.model_dump(mode="json")
    if not keys:
        typer.echo(yaml.safe_dump(dumped, sort_keys=False), nl=False)
        return
    for row in describe_keys(PipelineConfig, dumped):
        value = "" if row["value"] is None else f" = {json.dumps(row['value'])}"
        default = "" if row["default"] is None else f"  (default {json.dumps(row['default'])})"
        about = f"  # {row['description']}" if row["description"] else ""
        typer.echo(f"{row['key']}: {row['type']}{value}{default}{about}")


@app.command("train")
def train_command(
    ctx: typer.Context,
    env: str = typer.Option(..., "--env", help="goal-env id, e.g. FetchReach-v4"),
    method: Method = typer.Option("her", "--method", help="exploration / learning method"),
    epochs: int | None = typer.Option(
        None, "--epochs", min=1, help="training epochs (train.epochs)", show_default="50"
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="random seed"),
    skill_set: str | None = typer.Option(
        None, "--skill-set", help="skills of a skill-based method: K1, K2 or K3", show_default="K1"
    ),
    skills_profile: str = typer.Option(
        "paper", "--skills-profile", help="profile whose skill library a skill-based method uses"
    ),
    experiment: str = typer.Option("train", "--experiment", help="MLflow experiment"),
    env_kwargs: list[str] | None = env_kwarg_option("in_hand_probability=1"),
    overrides: list[str] | None = typer.Argument(
        None,
        help="dotted overrides of the task run, as run-pipeline's: train.her.strategy=future "
        "lookahead.search.branching_factor=3 macro.choice=scores param_noise.initial_std=0.05 "
        "(a key outside those sections is train's: her.replay_k=4)",
        show_default=False,
    ),
    dry_run: bool = typer.Option(False, "--dry-run", help="print the stage plan, run nothing"),
    show_config: bool = typer.Option(
        False, "--show-config", help="print the resolved run config (YAML) first"
    ),
) -> None:
    """Train one method on one env as a pipeline stage (reused once it finished); a
    skill-based method runs the skill library's stages first where they are not cached."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.config import (
        check_experiment_name,
        load_config,
        parse_override,
        validate,
        with_values,
    )
    from workbench.pipeline.profile import PipelineConfig, task_run_stage, with_library
    from workbench.run_config import RUN_SECTIONS, TaskRunConfig

    try:
        check_experiment_name(experiment)
    except ValueError as error:
        raise WorkbenchInputError(f"--experiment: {error}") from None
    run: dict[str, Any] = {"env": env, "method": method, "seed": seed, "skill_set": skill_set}
    if epochs is not None:
        run["train"] = {"epochs": epochs}
    values = []
    for text in overrides or []:
        parts, value = parse_override(text)
        values.append((parts if parts[0] in RUN_SECTIONS else ["train", *parts], value))
    for text in env_kwargs or []:
        parts, value = parse_override(text)
        values.append((["env_kwargs", *parts], value))
    config = validate(TaskRunConfig, with_values(run, values))
    stages = [task_run_stage(config)]
    if stages[0].needs:
        stages = with_library(stages, load_config(PipelineConfig, skills_profile).skills)
    dumped = config.model_dump(mode="json")
    _run_stages(ctx.obj, experiment, dumped, stages, 1, dry_run, show_config=show_config)


@app.command("evaluate")
def evaluate_command(
    ctx: typer.Context,
    policy: str = typer.Argument(
        ...,
        help="a task run's stage identity, its MLflow run id or run name ('herlase-K1 s0 "
        "PickAndMove'), or a policy.pt path",
    ),
    episodes: int = typer.Option(40, "--episodes", min=1, help="fresh episodes"),
    seed: int = typer.Option(0, "--seed", min=0, help="seed of the episodes' envs"),
    variant: str = typer.Option(
        "test",
        "--variant",
        help="test: the paper's test starts (its arguments apply over yours; a conflict is an "
        "error); train: your arguments alone",
    ),
    env_kwargs: list[str] | None = env_kwarg_option("in_hand_probability=0"),
    force: bool = typer.Option(
        False, "--force", help="apply your --env-kwarg values over the test variant's"
    ),
    video: Path | None = typer.Option(
        None,
        "--video",
        help="folder for an MP4 of every episode, also logged to the policy's MLflow run "
        "(headless: MUJOCO_GL=egl)",
    ),
    explore: bool = typer.Option(
        False,
        "--explore",
        help="act as training explores: through the action noise the run trained with "
        "(its stage's train.noise; the paper's for a bare policy file)",
    ),
    noise: list[str] | None = typer.Option(
        None,
        "--noise",
        help="with --explore: a field of that noise changed, KEY=VALUE (repeatable), e.g. "
        "random_eps=0, noise_std=0, grip=policy",
    ),
    best: bool = typer.Option(
        False, "--best", help="the policy of the run's best epoch (best_policy.pt), not its last"
    ),
    episodes_csv: Path | None = typer.Option(
        None,
        "--episodes-csv",
        help="also write every episode as a CSV row: goal, object start and end, distances "
        "to the goal, the phases it got to (a task policy, PAS included)",
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Test success of a trained policy on fresh episodes, under env arguments of your choice
    (e.g. only the starts with the object on the table); prints the arguments in effect."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    import json

    from workbench.config import apply_overrides
    from workbench.envs.phases import APPROACH_STEPS, PHASES
    from workbench.pipeline.evaluate import evaluate_policy, exploration_noise, find_policy

    if video is not None and video.exists() and not video.is_dir():
        raise WorkbenchInputError(f"--video '{video}' is a file, not a folder")
    if episodes_csv is not None and (episodes_csv.is_dir() or not episodes_csv.parent.is_dir()):
        raise WorkbenchInputError(
            f"--episodes-csv '{episodes_csv}' must be a file in an existing folder"
        )
    if noise and not explore:
        raise WorkbenchInputError(f"--noise {noise[0]} needs --explore (it changes that noise)")
    if video is not None:  # before any env is made: rendering reads MUJOCO_GL
        from workbench.envs.video import prepare_rendering

        prepare_rendering()
    path = find_policy(ctx.obj, policy, best)
    kwargs = apply_overrides({}, env_kwargs or [])
    acting = exploration_noise(path, noise or []) if explore else None
    result = evaluate_policy(
        path,
        episodes,
        seed,
        variant,
        kwargs,
        force=force,
        video=video,
        noise=acting,
        episodes_csv=episodes_csv,
    )
    if video is not None:
        result["videos_logged_to"] = _log_videos(ctx.obj, path, video)
    if as_json:
        print(json.dumps(result))
    else:
        low, high = result["interval_95"]
        Console().print(
            f"{result['env']} ({variant}, {result['env_kwargs'] or 'default arguments'}): "
            f"success {result['success_rate']:.3f} [{low:.2f}, {high:.2f}] over {episodes} "
            "episodes" + ("" if acting is None else f", acting through the noise {dict(acting)}"),
            markup=False,
        )
        if result["phases"] is not None:
            phases = result["phases"]
            got = ", ".join(f"{name} {phases[name]:.3f}" for name in PHASES)
            Console().print(
                f"episodes that got this far: {got}; steps held {phases['held_steps']:.3f}; "
                "closest approach (median) "
                f"{100 * phases['closest_approach_m']:.1f} cm; object to the goal (median) "
                f"closest {100 * phases['closest_to_goal_m']:.1f} cm, last "
                f"{100 * phases['last_to_goal_m']:.1f} cm, {_misses_height(phases)}; "
                f"first {APPROACH_STEPS} steps "
                f"head to the object {phases['heading_to_object']:+.2f}, to the goal "
                f"{phases['heading_to_goal']:+.2f} (mean cosine); critic's Q of the first "
                f"state {phases['q_start']:.1f}, return got {phases['return_start']:.1f}",
                markup=False,
            )
        if video is not None:
            Console().print(f"videos: {len(result['videos'])} MP4 files in {video}", markup=False)
        if episodes_csv is not None:
            Console().print(f"episodes: one row each in {episodes_csv}", markup=False)


def _misses_height(phases: dict[str, float | None]) -> str:
    """Where the unsolved episodes end, above (+) or below the goal, for ``evaluate``'s text."""
    above = phases["missed_above_goal_m"]
    return "none missed" if above is None else f"the misses' end above it {100 * above:+.1f} cm"


def _log_videos(home: Home, policy: Path, folder: Path) -> str | None:
    """The videos as artifacts (``videos/``) of the MLflow run of the policy's stage, when the
    policy lies in a finished stage folder whose run this home's tracking store holds."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.pipeline.artifacts import MANIFEST, StageFolder
    from workbench.pipeline.stage_runs import tracked_run_id
    from workbench.tracking import Tracker

    if not (policy.parent / MANIFEST).is_file():
        return None
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    run_id = tracked_run_id(StageFolder(policy.parent.parent, policy.parent.name), tracker)
    if run_id is None:  # an imported stage's own run is the one its import made here
        return None
    tracker.log_artifacts(run_id, folder, "videos")
    return run_id


@app.command("report")
def report_command(
    ctx: typer.Context,
    profile: str = typer.Argument("paper", help="profile whose experiment to report on"),
    overrides: list[str] | None = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
    by_start: int = typer.Option(
        0,
        "--by-start",
        min=0,
        help="also evaluate each run's final policy on this many fresh episodes from the "
        "table and as many in hand (a task without in-hand starts: from its own; policies "
        "from this home's stage cache)",
    ),
    starts_seed: int = typer.Option(
        0,
        "--starts-seed",
        min=0,
        help="with --by-start: the seed of the list of starts every policy of a task meets",
    ),
    draws: str = typer.Option(
        "",
        "--draws",
        help="with --by-start: other draws of the skill library (skills.seed values, e.g. "
        "2,3) whose runs of the same grids this home holds, reported beside the profile's "
        "own: the library as a random factor",
        show_default=False,
    ),
) -> None:
    """Success curves (PNG, SVG, PDF, CSV), summary tables, each method against HER and the
    timing table of a profile's runs, from MLflow alone (every finished run of its experiment
    that fits its grids); with --by-start, test success split by start, and with --draws
    over several skill libraries."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from rich.markdown import Markdown

    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.report import build_report

    library_draws = _library_draws(draws)
    config = load_config(PipelineConfig, profile, overrides or [])
    progress = Console(stderr=True)
    written = build_report(ctx.obj, config, by_start, starts_seed, progress.print, library_draws)
    console, text = Console(), written["report"].read_text()
    if console.is_terminal:  # rendered: headings, tables, the figures by name
        console.print(Markdown(text))
    else:  # piped: the Markdown itself, each table row one line
        print(text)
    console.print(f"written to {written['report'].parent}", soft_wrap=True)


def _library_draws(text: str) -> list[int]:
    """``--draws``' comma list of skill-library seeds."""
    items = [item.strip() for item in text.split(",")] if text.strip() else []
    if not all(item.isdigit() for item in items):
        raise WorkbenchInputError(
            f"--draws '{text}': give skills.seed values, whole numbers of 0 or more separated "
            "by commas (e.g. 2,3)"
        )
    return [int(item) for item in items]


@app.command("dashboard")
def dashboard_command(
    ctx: typer.Context,
    host: str = typer.Option(
        "127.0.0.1",
        "--host",
        help="address to listen on; anything but 127.0.0.1 lets other machines connect "
        "(prefer an SSH tunnel, see docs/dashboard.md)",
    ),
    port: int = typer.Option(8080, "--port", min=0, max=65535, help="port (the next free one)"),
) -> None:
    """Browse the home's task runs in the browser: 3D rollout replay, search trees, success
    curves (viser)."""
    _check_listen_address(host)
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from dashboard.app import serve

    serve(ctx.obj, host, port)


def _check_listen_address(host: str) -> None:
    """An address this machine can listen on (an IP of one of its interfaces, or a name that
    resolves to one), checked in a second, before the server starts."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    import socket

    if not host.strip():
        raise WorkbenchInputError(
            "--host '' would listen on every interface; give 127.0.0.1 (this machine alone) "
            "or, to let other machines connect, 0.0.0.0 (all interfaces)"
        )
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.settimeout(1)
            probe.bind((host, 0))
    except (OSError, UnicodeError, OverflowError) as error:
        raise WorkbenchInputError(
            f"--host '{host}' is no address this machine can listen on ({error}); "
            "use 127.0.0.1 (the default) or one of this machine's addresses"
        ) from None


SKILLS_PROFILE_HELP = "profile whose 'skills' section to use (pipelines/NAME.yaml) or YAML path"


def _skill_command(ctx: typer.Context, until: str, profile: str, overrides, jobs, dry_run) -> None:
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.skill_stages import skill_stages

    config = load_config(PipelineConfig, profile, overrides or [])
    stages = skill_stages(config.skills, until)
    _run_stages(
        ctx.obj, config.experiment, config.skills.model_dump(mode="json"), stages, jobs, dry_run
    )


def _skills_options(until: str, summary: str):
    def command(
        ctx: typer.Context,
        profile: str = typer.Argument("paper", help=SKILLS_PROFILE_HELP),
        overrides: list[str] | None = typer.Argument(
            None, help="dotted overrides, e.g. skills.epochs.grasp=50", show_default=False
        ),
        jobs: int = typer.Option(
            1, "--jobs", "-j", min=1, max=MAX_JOBS, help="stages run in parallel"
        ),
        dry_run: bool = typer.Option(False, "--dry-run", help="print the plan, run nothing"),
    ) -> None:
        _skill_command(ctx, until, profile, overrides, jobs, dry_run)

    command.__doc__ = summary
    return command


skills_app.command("train")(
    _skills_options("train", "Train transit, grasp and transfer on their scenes.")
)
skills_app.command("collect")(
    _skills_options("collect", "Record skill outcomes (training the skills first if needed).")
)
skills_app.command("fit")(
    _skills_options("fit", "Fit each skill's T and u (running train and collect if needed).")
)


@skills_app.command("export")
def skills_export_command(
    ctx: typer.Context,
    profile: str = typer.Argument(..., help=SKILLS_PROFILE_HELP),
    path: Path = typer.Argument(..., help="the bundle to write, a .tar.gz file"),
    overrides: list[str] | None = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
    precision: str = typer.Option(
        "float32",
        "--precision",
        help="float16 halves the skill models' weight matrices and checks that the search "
        "still chooses the same (recorded in the bundle)",
    ),
    with_records: bool = typer.Option(
        False, "--with-records", help="also the outcome records, to refit T and u elsewhere"
    ),
) -> None:
    """Pack a profile's finished skill library (policies, T and u, manifests, scores) into
    one file that 'workbench skills import' puts into another home's stage cache."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.skill_bundle import export_library

    config = load_config(PipelineConfig, profile, overrides or [])
    about = export_library(ctx.obj, config.skills, path, precision, with_records)
    check = about.get("precision_check")
    size = path.stat().st_size / 2**20
    typer.echo(f"wrote {path} ({size:.1f} MiB, {precision})")
    if check:
        typer.echo(
            "search at float16 against float32: first step agrees in "
            f"{check['first_step_agreement']:.3f} of {int(check['plans'])} plans, "
            f"identical trees {check['identical_trees']:.3f}, max |du| "
            f"{check['max_success_prob_difference']:.2g}, max object difference "
            f"{check['max_object_position_difference_cm']:.2g} cm"
        )


MAX_UNPACKED_OPTION = typer.Option(
    MAX_UNPACKED_MIB,
    "--max-unpacked-mib",
    min=1,
    max=1 << 20,
    help="refuse a bundle that unpacks to more than this (the paper's skill library: 16 MiB)",
)


@skills_app.command("import")
def skills_import_command(
    ctx: typer.Context,
    bundle: str = typer.Argument(
        ..., help="a shipped library's name (paper) or a bundle path from 'skills export'"
    ),
    max_unpacked_mib: int = MAX_UNPACKED_OPTION,
) -> None:
    """Put a skill-library bundle's stages into the home's stage cache under their own
    identities: pipelines then reuse them instead of training and fitting the skills."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.pipeline.skill_bundle import import_library

    table = Table("stage", "identity", "status", title="skill library")
    for stage in import_library(ctx.obj, bundle, max_unpacked_mib << 20):
        table.add_row(stage.name, stage.identity, stage.status)
    table_console().print(table)


@runs_app.command("export")
def runs_export_command(
    ctx: typer.Context,
    profile: str = typer.Argument(..., help="profile whose finished task runs to pack"),
    path: Path = typer.Argument(..., help="the bundle to write, a .tar.gz file"),
    overrides: list[str] | None = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
    rollout_epochs: int = typer.Option(
        3, "--rollout-epochs", help="epochs whose recorded rollouts go along, first to last"
    ),
    sign: Path | None = typer.Option(
        None, "--sign", help="an SSH private key: sign the bundle (BUNDLE.sig beside it)"
    ),
) -> None:
    """Pack the profile's task runs finished in this home (narrowed by overrides such as
    "seeds=[0]"): stage folders, MLflow params and metrics, a few epochs' rollouts."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.run_bundle import export_runs

    config = load_config(PipelineConfig, profile, overrides or [])
    if sign is not None and not sign.is_file():
        raise WorkbenchInputError(f"--sign {sign}: no such key file")
    about = export_runs(ctx.obj, config, path, rollout_epochs)
    typer.echo(f"wrote {path}: {about['runs']} task run(s), {about['bytes'] / 2**20:.1f} MiB")
    if sign is not None:
        from workbench.pipeline.signature import sign_bundle

        typer.echo(f"signed: {sign_bundle(path, sign)}")


@runs_app.command("import")
def runs_import_command(
    ctx: typer.Context,
    bundles: list[Path] = typer.Argument(
        ..., help="bundles written by 'workbench runs export', e.g. bundles/*.tar.gz"
    ),
    max_unpacked_mib: int = MAX_UNPACKED_OPTION,
    trusted: Path | None = typer.Option(
        None,
        "--trusted",
        help="an allowed-signers file (git's format): import only bundles signed by its keys",
    ),
) -> None:
    """Put bundles' task runs into this home's stage cache and its MLflow store; every
    bundle's index is checked before any is imported, a bundle with any mismatch is refused
    whole, a run the home already holds is kept as it is."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.pipeline.run_bundle import import_runs, run_bundle_index
    from workbench.pipeline.signature import trusted_signer

    for bundle in bundles:
        run_bundle_index(bundle)
        if trusted is not None:
            trusted_signer(bundle, trusted)
    table = Table("bundle", "stage", "identity", "status", title="task runs")
    for bundle in bundles:
        for stage in import_runs(ctx.obj, bundle, max_unpacked_mib << 20, trusted):
            table.add_row(bundle.name, stage.name, stage.identity, stage.status)
    table_console().print(table)


@runs_app.command("list")
def runs_list_command(
    ctx: typer.Context,
    as_json: bool = typer.Option(False, "--json", help="print one JSON object per run"),
) -> None:
    """The home's finished task runs: experiment, MLflow run name, task, line, seed, final
    test success, and the stage identity and run id that evaluate, runs verify and the
    dashboard take."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.pipeline.run_list import COLUMNS, task_run_rows

    rows = task_run_rows(ctx.obj)
    if as_json:
        for row in rows:
            print(json.dumps(row))
        return
    table = Table(*COLUMNS, title=f"{len(rows)} task run(s) in {ctx.obj.root}")
    for column in table.columns:
        column.overflow = "fold"
    for row in rows:
        table.add_row(*(cell_text(row[column]) for column in COLUMNS))
    Console().print(table)


@runs_app.command("verify")
def runs_verify_command(
    ctx: typer.Context,
    targets: list[str] = typer.Argument(
        ..., help="bundles (.tar.gz), or task runs of this home by stage identity or MLflow run id"
    ),
    episodes: int = typer.Option(
        100, "--episodes", min=1, max=100_000, help="fresh test episodes per final policy"
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="seeds the fresh episodes"),
) -> None:
    """Re-score each run's final policy and set it against what the run claims: the last
    point of its logged test curve, and each success from the report's seeded starts it
    carries. Exit status 1 if a claim is one its policy cannot reproduce (Fisher's exact
    test, p < 0.001): a forged curve."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.pipeline.verify import verify_runs

    table = Table("run", "claim", "logged", "re-scored", "p", "verdict", title="runs verify")
    forged = 0
    for target in targets:
        for claim in verify_runs(ctx.obj, target, episodes, seed):
            forged += not claim.reproduced
            table.add_row(
                claim.run,
                claim.claim,
                f"{claim.successes} / {claim.episodes}",
                f"{claim.rescored} / {claim.rescored_episodes}",
                f"{claim.p:.2g}",
                "reproduced" if claim.reproduced else "NOT REPRODUCED",
            )
    table_console().print(table)
    if forged:
        typer.echo(f"{forged} claim(s) the runs' own policies cannot reproduce", err=True)
        raise typer.Exit(1)


@skills_app.command("report")
def skills_report_command(
    ctx: typer.Context,
    profile: str = typer.Argument("paper", help=SKILLS_PROFILE_HELP),
    overrides: list[str] | None = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Per skill: test success, and T's and u's held-out scores against the references."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    import json

    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.skill_report import skills_report

    config = load_config(PipelineConfig, profile, overrides or [])
    report = skills_report(ctx.obj, config.skills)
    if as_json:
        print(json.dumps(report))
        return
    console = table_console()
    for table in _report_tables(report):
        console.print(table)


def _report_tables(report: dict[str, Any]) -> list[Table]:
    skills = report["skills"]
    keys = sorted({key for row in skills.values() for key in row})
    table = Table("metric", *skills, title="skill library (held-out records)")
    for key in keys:
        table.add_row(key, *(cell_text(row.get(key)) for row in skills.values()))
    return [table]


def library_hint(skills: dict[str, str]) -> str:
    """What the uncached skill stages (name -> identity) cost, and the shipped library's
    import when it holds them."""
    from workbench.pipeline.bundle import read_index
    from workbench.pipeline.skill_bundle import shipped_bundles

    line = (
        f"{len(skills)} skill stage(s) not cached: about 45-60 minutes on 2 cores at the "
        "paper's budget"
    )
    for name, bundle in shipped_bundles().items():
        shipped = {entry.identity for entry in read_index(bundle).stages.values()}
        needed = {identity for stage, identity in skills.items() if not stage.endswith("/collect")}
        if needed <= shipped:
            return f"{line}; 'workbench skills import {name}' puts the shipped library in place"
    return f"{line} (no shipped library holds them)"


def budget_lines(stages: list[Stage]) -> list[str]:
    """What the task runs among ``stages`` cost, one line per distinct budget."""
    from collections import Counter

    from workbench.pipeline.profile import run_budget
    from workbench.run_config import TaskRunConfig

    budgets = Counter(
        (run_budget(stage.config), stage.config.train.epochs)
        for stage in stages
        if isinstance(stage.config, TaskRunConfig)
    )
    return [
        f"{count} task run(s) of {epochs} epochs: {steps:,} env steps and {updates:,} "
        f"gradient updates each ({updates / steps:.2g} per env step)"
        for ((steps, updates), epochs), count in sorted(budgets.items())
    ]


def mlflow_line(home: Home, experiment: str, parent_run_id: str) -> str:
    """Where the runs are in MLflow's UI: the command that serves a local store, the page that
    opens on the experiment's runs, and the pipeline's parent run."""
    from mlflow import MlflowClient

    from workbench.redaction import redacted
    from workbench.tracking import ui_url

    uri = home.tracking_uri
    found = MlflowClient(uri).get_experiment_by_name(experiment)
    page = ui_url(found.experiment_id if found else "", uri)
    server = uri.startswith(("http://", "https://"))
    serve = "" if server else f"mlflow ui --backend-store-uri {uri}, then "
    return redacted(f"MLflow: {serve}{page}  (parent run {parent_run_id})")


def cluster_line(totals: dict[str, float]) -> str:
    """What the cluster added to a stage on average, and in which step."""
    from workbench.pipeline.runner import per_stage_cluster_seconds

    stages = totals["cluster/stages"]
    steps = per_stage_cluster_seconds(totals)
    parts = ", ".join(f"{step} {seconds:.2f}" for step, seconds in steps.items())
    added = sum(steps.values())
    return f"the cluster added {added:.2f} s a stage ({parts}) over {stages:.0f} stage(s)"


def _run_stages(
    home: Home,
    experiment: str,
    config: dict[str, Any],
    stages: list[Stage],
    jobs: int,
    dry_run: bool,
    ray_address: str | None = None,
    show_config: bool = False,
) -> None:
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.pipeline import run_pipeline, stage_identities, stage_order
    from workbench.pipeline.preflight import check_memory
    from workbench.pipeline.profile import REPORT_STAGE
    from workbench.pipeline.runner import COMPLETED, finished_stages, unneeded_stages
    from workbench.pipeline.stage import stage_label

    console = Console(stderr=True, soft_wrap=True)  # a line piped to a file stays one line
    ordered = stage_order(stages)
    identities = stage_identities(ordered)
    plan_console = Console(width=max(Console().width, 100))
    if show_config:
        import yaml

        plan_console.print(yaml.safe_dump(config, sort_keys=False), markup=False)
    if dry_run:
        check_memory([(stage.name, stage.config) for stage in ordered], jobs)  # run_pipeline's
        finished = finished_stages(ordered, identities, home)
        unneeded = unneeded_stages(ordered, finished)
        plan = Table("stage", "identity", "cached", title=f"{len(stages)} stage(s)")
        for stage in stages:
            cached = (
                "yes"
                if stage.name in finished
                else "not needed"
                if stage.name in unneeded
                else "no"
            )
            plan.add_row(stage.name, identities[stage.name], cached)
        plan_console.print(plan)
        for line in budget_lines(stages):
            plan_console.print(line, markup=False, soft_wrap=True)
        to_run = [s.name for s in stages if s.name not in finished | unneeded]
        skills = {name: identities[name] for name in to_run if name.startswith("skills/")}
        if skills:
            plan_console.print(library_hint(skills), markup=False, soft_wrap=True)
        return
    if any(getattr(getattr(s.config, "train", None), "video_every", None) for s in stages):
        from workbench.envs.video import prepare_rendering

        prepare_rendering()  # the workers it starts render with this process's MUJOCO_GL
    if ray_address is not None:
        try:
            import ray  # noqa: F401  # the optional extra
        except ImportError:
            raise WorkbenchInputError(
                "--ray needs Ray: pip install -e '.[ray]' (or pip install 'ray>=2.58,<3')"
            ) from None
    result = run_pipeline(
        stages,
        home=home,
        experiment=experiment,
        config=config,
        jobs=jobs,
        console=console,
        ray_address=ray_address,
    )
    # short stage labels; the identity (what `evaluate` takes) folds rather than being cut
    summary = Table("stage", "status", "success", "time", "identity", title="pipeline")
    for column in summary.columns:
        column.overflow = "fold"
    for name, outcome in result.outcomes.items():
        success = outcome.metrics.get("final/test_success_rate")
        summary.add_row(
            stage_label(name),
            outcome.status,
            "" if success is None else f"{success:.2f}",
            f"{outcome.seconds:.0f}s" if outcome.status == "finished" else "",
            outcome.identity,
        )
    console.print(summary)
    if result.cluster_seconds:
        console.print(cluster_line(result.cluster_seconds), markup=False)
    report = result.outcomes.get(REPORT_STAGE)
    if report is not None and report.status in COMPLETED:
        folder = publish_report(home, experiment, report.identity, result.run_id)
        console.print(f"report: {folder / 'report.md'}")
    console.print(mlflow_line(home, experiment, result.run_id), markup=False, soft_wrap=True)
    if not result.ok:
        raise typer.Exit(1)


def publish_report(home: Home, experiment: str, identity: str, run_id: str) -> Path:
    """The report stage's output, copied to ``HOME/reports/<experiment>/`` and logged as
    artifacts (``report/``) of the pipeline's parent run."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    import shutil

    from workbench.report.build import report_folder
    from workbench.tracking import Tracker

    folder = report_folder(home, experiment)
    shutil.copytree(home.stages / identity, folder, dirs_exist_ok=True)
    Tracker(home.tracking_uri, home.artifact_root).log_artifacts(run_id, folder, "report")
    return folder


app.command("worker")(worker_command)  # last: a command of the studies' other machines

HOME_EPILOG = (
    "Every command takes `--home H` (before or after its name; default `./workbench-home`, "
    f"or `${HOME_ENV}`): the folder holding the MLflow store, the stage cache and the studies."
)


def _note_home(typer_app: typer.Typer) -> None:
    """Each command's help ends with ``--home``, which the root takes and ``home_first``
    moves there from anywhere on the line."""
    for command in typer_app.registered_commands:
        command.epilog = command.epilog or HOME_EPILOG
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _note_home(group.typer_instance)


_note_home(app)


def click_command() -> Any:
    """The app as (typer's vendored) click runs it, its flags shown without a type: typer 0.29
    writes ``<bool>`` beside every ``--flag`` and ``--help``, which take no value."""
    command = typer.main.get_command(app)
    commands = [command]
    while commands:
        each = commands.pop()
        commands.extend(getattr(each, "commands", {}).values())
        for param in each.params:
            if getattr(param, "is_flag", False):
                param.metavar = ""
        each.get_help_option = _untyped(each.get_help_option)  # type: ignore[method-assign]
    return command


def _untyped(make_option: Any) -> Any:
    def help_option(ctx: Any) -> Any:
        option = make_option(ctx)
        if option is not None:
            option.metavar = ""
        return option

    return help_option


def main(argv: list[str] | None = None) -> None:
    """Console entry point: usage and input errors become one line and exit status 2."""
    try:
        args = home_first(sys.argv[1:] if argv is None else list(argv))
        code = click_command().main(args=args, prog_name="workbench", standalone_mode=False)
    except typer.Abort as error:
        if isinstance(error.__cause__, EOFError):  # click takes every EOFError for Ctrl-D
            _fail(f"input ended early (EOFError: {first_line(error.__cause__)}): a file cut short?")
        sys.exit(130)
    except typer.TyperException as error:  # usage errors (exit 2) and other CLI errors
        _fail(error.format_message(), getattr(error, "exit_code", 1))
    except WorkbenchInputError as error:
        _fail(str(error))
    except OSError as error:
        if error.errno not in UNWRITABLE:
            raise
        _fail(unwritable(error))
    except Exception as error:
        if not type(error).__module__.startswith("mlflow."):
            raise
        # the tracking store refused a request (a server of another version, say): one line
        _fail(
            "the MLflow tracking store refused a request: "
            f"{type(error).__name__}: {first_line(error)}"
        )
    sys.exit(code if isinstance(code, int) else 0)


UNWRITABLE = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT}
"""File-system errors that are the machine's state, not a defect: one line, not a traceback."""


def unwritable(error: OSError) -> str:
    """One line naming the path that could not be written, and the fix; finished stages and
    runs are never touched by the failed write."""
    path = f" '{error.filename}'" if error.filename else ""
    if error.errno in (errno.ENOSPC, errno.EDQUOT):
        fix = "free space on its disk and rerun: finished stages are kept, interrupted ones resume"
    else:
        fix = "check its permissions, or pass a --home that can be written"
    return f"cannot write{path} ({error.strerror}); {fix}"


def home_first(args: list[str]) -> list[str]:
    """``--home H`` (or ``--home=H``) moved before the subcommand, wherever it was given:
    ``workbench dashboard --home H`` means what ``workbench --home H dashboard`` does."""
    end = args.index("--") if "--" in args else len(args)
    for index, arg in enumerate(args[:end]):
        if arg.startswith("--home="):
            return [arg, *args[:index], *args[index + 1 :]]
        if arg == "--home" and index + 1 < end:
            return [arg, args[index + 1], *args[:index], *args[index + 2 :]]
    return args


MAX_MESSAGE = 1_000
"""The longest error line the CLI prints, whatever raised it."""


def _fail(message: str, code: int = 2) -> None:
    from workbench.redaction import redacted  # no message shows a password, whatever raised it

    line = cut(redacted(" ".join(message.split())), MAX_MESSAGE)
    print(f"workbench: error: {line}", file=sys.stderr)
    sys.exit(code)

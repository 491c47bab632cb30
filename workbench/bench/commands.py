"""`workbench bench ...`: benchmarks a user can rerun; each prints the machine it ran on."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal, cast

import typer
from rich.console import Console
from rich.table import Table

from workbench.errors import WorkbenchInputError
from workbench.machine import machine_info

if TYPE_CHECKING:
    from workbench.rl.config import EnvStepping


def check_option(check: Callable[[str], str], value: str, option: str) -> None:
    """A ValueError from ``check`` as the one-line input error for ``option``."""
    try:
        check(value)
    except ValueError as error:
        raise WorkbenchInputError(f"invalid value for '{option}': {value!r} ({error})") from None


def env_kwarg_option(example: str) -> Any:
    return typer.Option(
        None,
        "--env-kwarg",
        help=f"KEY=VALUE keyword argument of gym.make (repeatable), e.g. {example}",
        show_default=False,
    )


def emit(report: dict[str, Any], as_json: bool, title: str, columns: dict[str, str]) -> None:
    """One JSON object, or a table of ``report["envs"]`` (header -> row key) and the machine."""
    if as_json:
        print(json.dumps(report))
        return
    table = Table("env", *columns, title=title)
    for env_id, row in report["envs"].items():
        table.add_row(row.get("env", env_id), *(str(row.get(key, "")) for key in columns.values()))
    console = Console()
    console.print(table)
    console.print(report["machine"])


bench_app = typer.Typer(
    help="Benchmarks a user can rerun; each prints the machine it ran on.",
    rich_markup_mode="markdown",
)


@bench_app.command("train")
def bench_train_command(
    ctx: typer.Context,
    env: list[str] | None = typer.Option(
        None,
        "--env",
        help="env id (repeatable)",
        show_default="FetchPickAndPlace-v4; with --budget, workbench/PickAndMove-v0",
    ),
    steps: int = typer.Option(2000, "--steps", min=100, help="timed env steps per learner"),
    repeats: int = typer.Option(3, "--repeats", min=1, help="alternating measurements, median"),
    n_envs: int | None = typer.Option(
        None,
        "--envs",
        min=1,
        help="env instances per learner; more than 1 steps each on a thread or in a process "
        "of its own (--stepping); with --budget, the profile's (train.n_envs=N)",
        show_default="1",
    ),
    stepping: str | None = typer.Option(
        None,
        "--stepping",
        help="where ours steps more than one env: threads or processes (SB3: SubprocVecEnv); "
        "with --budget, the profile's (train.env_stepping=...)",
        show_default="processes",
    ),
    budget: str | None = typer.Option(
        None,
        "--budget",
        help="instead: where this profile's task run spends its time (HER and HERLASE side "
        "by side, as the pipeline runs them), in ms per env step, e.g. authors-code",
    ),
    overrides: list[str] | None = typer.Argument(
        None, help="with --budget: the profile's keys, e.g. train.cycles=400", show_default=False
    ),
    epochs: int = typer.Option(
        1, "--epochs", min=1, help="with --budget: epochs measured of each run"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Env steps per second with one update per step, ours against SB3 when it is installed;
    with --budget, a profile's task runs broken down part by part and projected to the
    profile's whole run."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.train_speed import bench_train
    from workbench.envs.registry import check_env_id

    env_ids = env or ["FetchPickAndPlace-v4"]
    for env_id in env_ids:
        check_option(check_env_id, env_id, "--env")
    parallel = ("threads", "processes")
    if stepping is not None and stepping not in parallel:
        raise WorkbenchInputError(
            f"invalid value for '--stepping': {stepping!r} (allowed: {', '.join(parallel)})"
        )
    if budget is not None:
        if n_envs is not None or stepping is not None:
            raise WorkbenchInputError(
                "'--envs' and '--stepping' do not go with '--budget': the run steps its envs "
                "as the profile says (set train.n_envs=N or train.env_stepping=... instead)"
            )
        env_ids = env or ["workbench/PickAndMove-v0"]
        report = _budget_report(ctx, budget, overrides or [], env_ids, epochs)
        emit_budget(report, as_json, f"bench train --budget {budget} {' '.join(overrides or [])}")
        return
    if overrides:
        raise WorkbenchInputError(
            f"unexpected argument {overrides[0]!r}: profile keys go with '--budget' only"
        )
    where = cast("EnvStepping", stepping or "processes")
    report = {
        "machine": machine_info(),
        "steps": steps,
        "repeats": repeats,
        "envs": bench_train(env_ids, steps, repeats, n_envs or 1, where),
    }
    emit(
        report,
        as_json,
        "bench train",
        {
            "ours (steps/s)": "env_steps_per_s",
            "SB3 (steps/s)": "sb3_env_steps_per_s",
            "ratio": "ratio",
        },
    )


def emit_budget(report: dict[str, Any], as_json: bool, title: str) -> None:
    """One JSON object, or a table of each part's ms per env step, a column per run."""
    if as_json:
        print(json.dumps(report))
        return
    runs = report["envs"]
    labels = [f"{row['env'].removeprefix('workbench/')} {row['method']}" for row in runs.values()]
    table = Table("ms per env step", *labels, title=title)
    parts = dict.fromkeys(part for row in runs.values() for part in row["ms_per_step"])
    for part in sorted(parts, key=lambda name: (name in ("other", "total"), name)):
        table.add_row(part, *(f"{row['ms_per_step'].get(part, 0.0):.3f}" for row in runs.values()))
    for key in ("seconds_per_epoch", "projected_seconds_per_run", "runs_side_by_side"):
        table.add_row(key, *(str(row[key]) for row in runs.values()))
    console = Console()
    console.print(table)
    console.print(f"projected_seconds_side_by_side: {report['projected_seconds_side_by_side']}")
    console.print(report["machine"])


def _budget_report(
    ctx: typer.Context, profile: str, overrides: list[str], env_ids: list[str], epochs: int
) -> dict[str, Any]:
    """``bench_budget`` of HER and HERLASE per env (HERLASE on the profile's skill library)."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.train_speed import bench_budget
    from workbench.config import load_config
    from workbench.envs.registry import TASK_ENVS
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.skill_report import load_library

    for env_id in env_ids:
        if env_id not in TASK_ENVS:
            raise WorkbenchInputError(
                f"invalid value for '--env': {env_id!r} with --budget (allowed: "
                f"{', '.join(TASK_ENVS)})"
            )
    config = load_config(PipelineConfig, profile, overrides)
    if epochs > config.train.epochs:
        raise WorkbenchInputError(
            f"invalid value for '--epochs': {epochs} (allowed: 1 to the run's "
            f"{config.train.epochs} epochs)"
        )
    load_library(ctx.obj, config.skills)  # here, so that a missing library is one line
    library = functools.partial(load_library, ctx.obj, config.skills)
    rows = {}
    for env_id in env_ids:
        for method, row in bench_budget(
            config, env_id, ["her", "herlase"], library, epochs
        ).items():
            rows[f"{env_id} {method}"] = row
    return {
        "machine": machine_info(),
        "budget": profile,
        "overrides": overrides,
        "envs": rows,
        # the runs of an env run side by side: the pair takes as long as its slower run
        "projected_seconds_side_by_side": max(
            row["projected_seconds_per_run"] for row in rows.values()
        ),
    }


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
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.env_speed import bench_envs
    from workbench.envs.registry import WORKBENCH_ENVS, check_env_id

    env_ids = env or list(WORKBENCH_ENVS)
    for env_id in env_ids:
        check_option(check_env_id, env_id, "--env")
    report = {
        "machine": machine_info(),
        "steps": steps,
        "episodes": episodes,
        "envs": bench_envs(env_ids, steps, episodes),
    }
    emit(
        report,
        as_json,
        "bench envs",
        {
            "steps/s": "steps_per_s",
            "all cores": "steps_per_s_parallel",
            "physics limit": "physics_limit_steps_per_s",
            "fraction": "fraction_of_limit",
            "scripted": "scripted_success",
        },
    )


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
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.learn import bench_learn
    from workbench.config import apply_overrides, validate
    from workbench.run_config import TaskRunConfig

    train = apply_overrides({"epochs": epochs}, overrides or [])
    run = validate(TaskRunConfig, {"env": env, "seed": seed, "train": train})
    _report_learning(run, lambda on_epoch: bench_learn(run, on_epoch), as_json)


@bench_app.command("pas")
def bench_pas_command(
    method: Literal["pas", "her_pas"] = typer.Option("her_pas", "--method", help="the method"),
    env: str = typer.Option("workbench/PickAndMove-v0", "--env", help="one of the paper's tasks"),
    epochs: int = typer.Option(25, "--epochs", min=1, help="training epochs"),
    seed: int = typer.Option(0, "--seed", min=0, help="random seed"),
    env_kwargs: list[str] | None = env_kwarg_option("in_hand_probability=1"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object at the end"),
    overrides: list[str] | None = typer.Argument(
        None,
        help="dotted overrides of the task run, e.g. train.episode_length=10 macro.choice=scores",
        show_default=False,
    ),
) -> None:
    """Test success per epoch of PAS or HER-PAS over oracle skills (the scenes' scripted
    controllers), so that only the meta-controller learns (no caching, no tracking)."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.learn import bench_pas
    from workbench.config import apply_overrides, validate
    from workbench.run_config import TaskRunConfig

    config = apply_overrides(
        {"env": env, "method": method, "seed": seed, "train": {"epochs": epochs}}, overrides or []
    )
    config["env_kwargs"] = apply_overrides({}, env_kwargs or [])
    run = validate(TaskRunConfig, config)
    _report_learning(run, lambda on_epoch: bench_pas(run, on_epoch), as_json)


def _report_learning(
    run: Any, train: Callable[[Callable[[int, dict[str, float]], None]], dict], as_json: bool
) -> None:
    """Run ``train(on_epoch)``, a line per epoch, then the report (one JSON object with
    ``--json``): the machine, the run's config, the test-success curve and the summary."""
    console = Console(stderr=as_json)
    curve: list[float] = []

    def on_epoch(epoch: int, metrics: dict[str, float]) -> None:
        curve.append(metrics["test/success_rate"])
        console.print(
            f"epoch {epoch:>3}/{run.train.epochs}  test success "
            f"{metrics['test/success_rate']:.2f}  train success "
            f"{metrics['train/success_rate']:.2f}  env steps {int(metrics['env_steps'])}  "
            f"wall {metrics['time/wall_s']:.0f}s"
        )

    summary = train(on_epoch)
    report = {
        "machine": machine_info(),
        "env": run.env,
        "method": run.method,
        "seed": run.seed,
        "config": run.model_dump(mode="json"),
        "test_success": curve,
        **summary,
    }
    if as_json:
        print(json.dumps(report))
    else:
        console.print(report["machine"])


@bench_app.command("search")
def bench_search_command(
    ctx: typer.Context,
    profile: str = typer.Option("paper", "--profile", help="profile whose skill library to use"),
    env: str = typer.Option("workbench/PickAndMove-v0", "--env", help="task env id"),
    branching: list[int] | None = typer.Option(
        None, "--branching", help="branching factor (repeatable)", show_default="5, 10, 15"
    ),
    height: int | None = typer.Option(
        None, "--height", min=1, help="tree height", show_default="the profile's"
    ),
    episodes: int = typer.Option(
        20, "--episodes", min=1, help="episodes per measurement, of each explorer"
    ),
    device: str = typer.Option(
        "cpu", "--device", help="where the search's networks run: cpu, cuda, cuda:N"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Planning time per episode against the branching factor, on the fitted skill models."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.config import load_config
    from workbench.envs.registry import TASK_ENVS
    from workbench.methods.herlase.config import LookaheadConfig
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.skill_report import load_library
    from workbench.search.config import check_device
    from workbench.search_timing import bench_search

    if env not in TASK_ENVS:
        raise WorkbenchInputError(
            f"invalid value for '--env': {env!r} (allowed: {', '.join(TASK_ENVS)})"
        )
    factors = branching or [5, 10, 15]
    if min(factors) < 1:
        raise WorkbenchInputError(f"invalid value for '--branching': {min(factors)} (must be >= 1)")
    check_option(check_device, device, "--device")
    config = load_config(PipelineConfig, profile, [f"lookahead.search.device={device}"])
    search = config.section(LookaheadConfig).search
    if height is not None:
        search = search.model_copy(update={"max_height": height})
    library = load_library(ctx.obj, config.skills)
    report = {
        "machine": machine_info(),
        **bench_search(library, env, factors, search, episodes),
    }
    if as_json:
        print(json.dumps(report))
        return
    table = Table(
        "B", "H", "plan s/episode", "nodes/search", "nodes/s", "episode ratio", "paper s/episode"
    )
    for row in report["branching"].values():
        table.add_row(
            *(
                f"{row[key]:.3g}" if isinstance(row[key], float) else str(row[key])
                for key in (
                    "branching_factor",
                    "max_height",
                    "seconds_per_episode",
                    "nodes_per_search",
                    "nodes_per_second",
                    "episode_ratio",
                    "paper_seconds_per_episode",
                )
            )
        )
    console = Console()
    console.print(table)
    console.print(report["machine"])


@bench_app.command("grasp-gap")
def bench_grasp_gap_command(
    ctx: typer.Context,
    profile: str = typer.Option("quick", "--profile", help="profile whose task run to train"),
    env: str = typer.Option("workbench/PutAInsideB-v0", "--env", help="one of the paper's tasks"),
    method: Literal["her", "herlase"] = typer.Option("herlase", "--method", help="the method"),
    seed: int = typer.Option(0, "--seed", min=0, help="random seed"),
    offline_factor: float = typer.Option(
        10.0, "--offline-factor", min=0.0, help="offline updates, in multiples of the run's"
    ),
    episodes: int = typer.Option(40, "--episodes", min=1, help="test episodes per start kind"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object at the end"),
    overrides: list[str] | None = typer.Argument(
        None, help="dotted overrides of the profile, e.g. train.epochs=5", show_default=False
    ),
) -> None:
    """What stops the task policy from learning the table starts its exploration solves: one
    number per hypothesis (data, values and actions, updates, start split) from one run."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.grasp_gap import grasp_gap
    from workbench.config import load_config
    from workbench.envs.registry import TASK_ENVS
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.skill_report import load_library

    if env not in TASK_ENVS:
        raise WorkbenchInputError(
            f"invalid value for '--env': {env!r} (allowed: {', '.join(TASK_ENVS)})"
        )
    config = load_config(PipelineConfig, profile, overrides or [])
    run = config.task_run(env, method, seed)
    library = load_library(ctx.obj, config.skills) if method == "herlase" else None
    console = Console(stderr=as_json)

    def on_epoch(epoch: int, metrics: dict[str, float]) -> None:
        console.print(
            f"epoch {epoch:>3}/{run.train.epochs}  test {metrics['test/success_rate']:.2f}"
            f"  train {metrics['train/success_rate']:.2f}  wall {metrics['time/wall_s']:.0f}s"
        )

    report = {
        "machine": machine_info(),
        "env": env,
        "method": method,
        "seed": seed,
        "config": run.model_dump(mode="json"),
        **grasp_gap(run, library, on_epoch, offline_factor, episodes),
    }
    if as_json:
        print(json.dumps(report))
    else:
        console.print_json(json.dumps({k: v for k, v in report.items() if k != "config"}))


@bench_app.command("clone")
def bench_clone_command(
    profile: str = typer.Option("quick", "--profile", help="profile whose task run's network"),
    env: str = typer.Option("workbench/PutAInsideB-v0", "--env", help="one of the paper's tasks"),
    seed: int = typer.Option(0, "--seed", min=0, help="random seed"),
    demos: int = typer.Option(200, "--demos", min=2, help="scripted table-start episodes"),
    updates: int = typer.Option(5000, "--updates", min=1, help="Adam steps of the actor"),
    episodes: int = typer.Option(40, "--episodes", min=1, help="test episodes from the table"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object at the end"),
    overrides: list[str] | None = typer.Argument(
        None, help="dotted overrides of the profile, e.g. train.network.hidden=[256,256]"
    ),
) -> None:
    """Can the task policy's network represent the table starts? Its actor cloned from the
    scripted controller's table-start episodes alone, then run from fresh table starts."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.script_cloning import script_cloning
    from workbench.config import load_config
    from workbench.envs.registry import TASK_ENVS
    from workbench.pipeline.profile import PipelineConfig

    if env not in TASK_ENVS:
        raise WorkbenchInputError(
            f"invalid value for '--env': {env!r} (allowed: {', '.join(TASK_ENVS)})"
        )
    config = load_config(PipelineConfig, profile, overrides or [])
    run = config.task_run(env, "her", seed)
    report = {
        "machine": machine_info(),
        "env": env,
        "seed": seed,
        "network": run.train.network.model_dump(mode="json"),
        **script_cloning(run, demos, updates, episodes=episodes),
    }
    if as_json:
        print(json.dumps(report))
    else:
        Console().print_json(json.dumps(report))


@bench_app.command("explore")
def bench_explore_command(
    ctx: typer.Context,
    profile: str = typer.Option("paper", "--profile", help="profile whose HERLASE run and library"),
    env: str = typer.Option("workbench/PickAndMove-v0", "--env", help="one of the paper's tasks"),
    skill_set: str | None = typer.Option(
        None,
        "--skill-set",
        help="skill set the search plans over",
        show_default="the profile's first",
    ),
    episodes: int = typer.Option(200, "--episodes", min=1, help="episodes, from seeded starts"),
    progress: float = typer.Option(
        0.0,
        "--progress",
        min=0.0,
        max=1.0,
        help="where in the run's schedule to explore (0: the first epoch's eps, 1: the last's)",
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="the run's seed (search, noise, policy)"),
    env_kwargs: list[str] | None = env_kwarg_option("in_hand_probability=0"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    overrides: list[str] | None = typer.Argument(
        None, help="dotted overrides of the profile, e.g. lookahead.call_steps=skill_acted"
    ),
) -> None:
    """What HERLASE's exploration reaches from the task's starts with the profile's skill
    library: per skill, calls and the fraction that reached their sub-goal; per episode,
    the object reached, held, lifted, the task solved (the task policy untrained)."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.exploration import explore_from_starts
    from workbench.config import apply_overrides, load_config, validate
    from workbench.envs.registry import TASK_ENVS
    from workbench.pipeline.profile import PipelineConfig
    from workbench.pipeline.skill_report import load_library
    from workbench.run_config import TaskRunConfig
    from workbench.skills.library import SKILL_SETS

    if env not in TASK_ENVS:
        raise WorkbenchInputError(
            f"invalid value for '--env': {env!r} (allowed: {', '.join(TASK_ENVS)})"
        )
    config = load_config(PipelineConfig, profile, overrides or [])
    chosen = skill_set or config.skill_sets[0]
    if chosen not in SKILL_SETS:
        allowed = ", ".join(SKILL_SETS)
        raise WorkbenchInputError(
            f"invalid value for '--skill-set': {chosen!r} (allowed: {allowed})"
        )
    run = config.task_run(env, "herlase", seed, chosen)
    kwargs = {**run.env_kwargs, **apply_overrides({}, env_kwargs or [])}
    run = validate(TaskRunConfig, {**run.model_dump(), "env_kwargs": kwargs})
    library = load_library(ctx.obj, config.skills)
    report = {
        "machine": machine_info(),
        "env": env,
        "env_kwargs": kwargs,
        "skill_set": chosen,
        "seed": seed,
        **explore_from_starts(run, library, episodes, progress),
    }
    if as_json:
        print(json.dumps(report))
        return
    table = Table("skill", "calls", "reached its sub-goal", title=f"{env}, {chosen}, {kwargs}")
    for name, row in report["skills"].items():
        table.add_row(name, str(row["calls"]), f"{row['reached_subgoal']:.3f}")
    console = Console()
    console.print(table)
    got = ", ".join(f"{name} {value:.3f}" for name, value in report["episodes_that"].items())
    console.print(f"episodes ({episodes}) that got this far: {got}", markup=False)
    console.print(report["machine"])


@bench_app.command("intervals")
def bench_intervals_command(
    seeds: list[int] | None = typer.Option(
        None, "--seeds", min=2, max=100, help="seeds per line (repeatable)", show_default="3, 5, 10"
    ),
    trials: int = typer.Option(
        10_000, "--trials", min=100, max=1_000_000, help="simulated lines per seed count"
    ),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """What the report's "95 %" interval is at a few seeds: the fraction of simulated lines
    (normal seeds) whose bootstrap interval of the mean covers the true mean; and the
    smallest one-sided permutation p that n seeds a side can give."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    import math

    from workbench.report.statistics import interval_coverage

    rows = [
        {
            "seeds": count,
            "coverage": interval_coverage(count, trials),
            "smallest_permutation_p": 1 / math.comb(2 * count, count),
        }
        for count in seeds or [3, 5, 10]
    ]
    report = {"machine": machine_info(), "trials": trials, "rows": rows}
    if as_json:
        print(json.dumps(report))
        return
    table = Table(
        "seeds a side", "coverage of the 95 % interval", "smallest one-sided p", title="intervals"
    )
    for row in rows:
        table.add_row(
            str(row["seeds"]), f"{row['coverage']:.3f}", f"{row['smallest_permutation_p']:.2g}"
        )
    console = Console()
    console.print(table)
    console.print(f"{trials:,} simulated lines per row (normal seeds, mean 0.5, sd 0.15)")
    console.print(report["machine"])


@bench_app.command("cluster")
def bench_cluster_command(
    overrides: list[str] | None = typer.Argument(
        None, help="dotted overrides of the profile", show_default=False
    ),
    profile: str = typer.Option("smoke", "--profile", help="the profile run both ways"),
    nodes: int = typer.Option(2, "--nodes", min=1, max=16, help="one-CPU nodes, and --jobs"),
    run_seconds: float = typer.Option(
        1100.0, "--run-seconds", min=1.0, help="one paper run's cost, for the projection"
    ),
    grid_runs: int = typer.Option(158, "--grid-runs", min=1, help="the paper grid's runs"),
    cores: int = typer.Option(2, "--cores", min=1, max=1024, help="cores per projected node"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """The Ray executor's overhead: the profile on a local cluster of one-CPU nodes against
    --jobs on this machine, in one run; and the paper grid's makespan on 1, 10 and 50 nodes
    projected from a run's cost and the overhead per stage measured."""
    # lazy imports: the CLI starts without torch, mujoco and mlflow
    from workbench.bench.cluster import bench_cluster, projected_makespan
    from workbench.config import load_config
    from workbench.pipeline.profile import PipelineConfig, build_stages

    stages = len(build_stages(load_config(PipelineConfig, profile, overrides or [])))
    measured = bench_cluster(profile, overrides or [], nodes)
    per_stage = max(0.0, measured["ray_s"] - measured["jobs_s"]) * nodes / stages
    projection = [
        projected_makespan(grid_runs, run_seconds, per_stage, count, cores) for count in (1, 10, 50)
    ]
    report = {
        "machine": machine_info(),
        **measured,
        "stages": stages,
        "overhead_per_stage_s": per_stage,
        "projection": projection,
    }
    if as_json:
        print(json.dumps(report))
        return
    console = Console()
    console.print(
        f"{profile} ({stages} stages): --jobs {nodes} {measured['jobs_s']:.0f} s, --ray on "
        f"{nodes} one-CPU nodes {measured['ray_s']:.0f} s, ratio {measured['ratio']:.2f}; "
        f"overhead {per_stage:.1f} s per stage"
    )
    steps = measured["cluster_steps_s"]
    console.print(
        f"a stage on the cluster, {sum(steps.values()):.2f} s around it: "
        + ", ".join(f"{step} {seconds:.2f}" for step, seconds in steps.items())
    )
    table = Table("nodes", "slots", "waves", "ideal", "projected", title="paper grid")
    for row in projection:
        table.add_row(
            str(row["nodes"]),
            str(row["slots"]),
            str(row["waves"]),
            f"{row['ideal_s'] / 60:.0f} min",
            f"{row['makespan_s'] / 60:.0f} min",
        )
    console.print(table)
    console.print(report["machine"])

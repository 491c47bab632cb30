"""``workbench report PROFILE``: a profile's report from what MLflow and the stage cache hold,
rather than from one pipeline run's stages (the ``report`` stage)."""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path

import pandas as pd

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.by_start import success_by_start
from workbench.pipeline.profile import (
    TIMING_STAGE,
    PipelineConfig,
    RunGrid,
    Variant,
    build_stages,
)
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.pipeline.stage_runs import tracked_run_id
from workbench.redaction import redacted
from workbench.report import MAIN_FIGURE
from workbench.report.build import report_folder, write_report
from workbench.report.curves import report_runs, run_curves
from workbench.report.draws import uses_library
from workbench.tracking import STAGE_TAG, Tracker


def grid_curves(
    curves: pd.DataFrame, grids: Mapping[str, RunGrid], variants: Mapping[str, Variant]
) -> dict[str, pd.DataFrame]:
    """The curves of each grid's runs (a variant's under its name)."""
    figures = {}
    for name, grid in grids.items():
        labels = set().union(*grid.lines(variants).values())
        figures[name] = curves[
            curves["task"].isin(grid.tasks)
            & curves["method"].isin(labels)
            & curves["seed"].isin(grid.seeds)
        ]
    return figures


def task_stages(config: PipelineConfig) -> dict[str, dict[str, str]]:
    """The profile's task runs, finished or not: stage identity -> the stage's tags."""
    stages = build_stages(config)
    identities = stage_identities(stage_order(stages))
    return {
        identities[stage.name]: {k: str(v) for k, v in stage.tags.items()}
        for stage in stages
        if stage.name.startswith("train/")
    }


def cached_task_runs(
    home: Home, stages: Mapping[str, dict[str, str]], tracker: Tracker
) -> dict[str, tuple[str, dict[str, str]]]:
    """Of a profile's task runs (``task_stages``), those finished in the home's stage cache,
    by identity: the run that produced each (when this tracking store holds it) and the
    stage's tags."""
    runs = {}
    for identity, tags in stages.items():
        folder = StageFolder(home.stages, identity)
        if folder.is_finished():
            run_id = tracked_run_id(folder, tracker)
            if run_id is not None:
                runs[identity] = (run_id, tags)
    return runs


def with_library_draw(config: PipelineConfig, draw: int) -> PipelineConfig:
    """``config`` with the skill library of another draw (``skills.seed``)."""
    skills = config.skills.model_copy(update={"seed": draw})
    return config.model_copy(update={"skills": skills})


def draws_by_start(
    home: Home,
    tracker: Tracker,
    config: PipelineConfig,
    draws: Collection[int],
    by_start: pd.DataFrame,
    episodes: int,
    starts_seed: int = 0,
    progress: Callable[[str], None] = lambda line: None,
) -> tuple[pd.DataFrame, set[str]]:
    """The profile's ``by_start`` rows, its skill-based runs' under its own draw of the skill
    library (``skills.seed``) and the others' with ``draw`` NaN (their runs are the same on
    every draw), then the skill-based task runs of the same grids on each other of ``draws``
    that this home holds finished, evaluated from each start (``success_by_start``); second,
    the stage identities of those other draws' runs, which the report does not count as left
    out."""
    own = config.skills.seed
    drawn_lines = by_start["method"].map(uses_library)
    frames = [by_start.assign(draw=drawn_lines.map({True: float(own), False: float("nan")}))]
    identities: set[str] = set()
    for draw in sorted(set(draws) - {own}):
        stages = task_stages(with_library_draw(config, draw))
        drawn = {i: tags for i, tags in stages.items() if "skill_set" in tags}
        identities |= set(drawn)
        cached = cached_task_runs(home, drawn, tracker)
        rows = success_by_start(home, tracker, cached, episodes, starts_seed, progress=progress)
        frames.append(rows.assign(draw=float(draw)))
    return pd.concat(frames, ignore_index=True), identities


def build_report(
    home: Home,
    config: PipelineConfig,
    by_start_episodes: int = 0,
    starts_seed: int = 0,
    progress: Callable[[str], None] = lambda line: None,
    draws: Sequence[int] = (),
) -> dict[str, Path]:
    """``reports/<experiment>/`` under the home, from MLflow alone, for a ``PipelineConfig``:
    every finished task run of its experiment that belongs to one of its grids, and the
    latest finished timing stage's figures. With ``by_start_episodes`` each of those runs'
    final policies is also evaluated from each start (``success_by_start``); with ``draws``
    too, so are the skill-based runs of the same grids on each of those draws of the skill
    library (``draws_by_start``; the report's section on the library as a random factor)."""
    if draws and not by_start_episodes:
        raise WorkbenchInputError(
            "--draws compares final policies from their starts: give --by-start N too "
            "(the paper's: 200)"
        )
    if not home.has_tracking_store():
        raise WorkbenchInputError(
            f"experiment '{config.experiment}' holds no finished task runs: {home.root} "
            "holds no runs at all"
        )
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    stages = task_stages(config)
    cached = cached_task_runs(home, stages, tracker)
    # a run of the experiment under another config (an earlier profile or code) is left out
    runs, left_out = report_runs(tracker, config.experiment, cached, stages)
    curves = run_curves(tracker, list(runs.values()))
    if curves.empty:
        other = f" ({len(left_out)} of another config)" if len(left_out) else ""
        raise WorkbenchInputError(
            f"experiment '{config.experiment}' holds no finished task runs of the profile's "
            f"config in {redacted(home.tracking_uri)}{other}"
        )
    timed = [
        run
        for run in tracker.finished_runs(config.experiment, STAGE_TAG)
        if run.data.tags[STAGE_TAG] == TIMING_STAGE
    ]
    timing = max(timed, key=lambda run: run.info.start_time).data.metrics if timed else None
    # the profile's finished stages in this home: the policies there are to evaluate, once
    by_start = (
        success_by_start(home, tracker, cached, by_start_episodes, starts_seed, progress=progress)
        if by_start_episodes
        else None
    )
    by_draw = None
    if by_start is not None and draws:
        rows, drawn = draws_by_start(
            home, tracker, config, draws, by_start, by_start_episodes, starts_seed, progress
        )
        left_out = left_out[~left_out["identity"].isin(drawn)]
        by_draw = (rows, config.skills.seed)
    folder = report_folder(home, config.experiment)
    grids = config.grids()
    figures = grid_curves(curves, grids, config.variants)
    planned = grids[MAIN_FIGURE].lines(config.variants)
    return write_report(
        folder, config.experiment, figures, timing, by_start, left_out, planned, by_draw
    )

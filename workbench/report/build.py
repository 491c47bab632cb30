"""The report of a profile: per figure (the main grid, and each further grid such as the
skill-set or high-wall experiment) the success plot and the summary table; the timing table;
every curve as CSV. Written by the pipeline's `report` stage from exactly its task runs, and by
`workbench report PROFILE` from whatever the experiment holds in MLflow."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.pipeline.artifacts import StageFolder
from workbench.pipeline.profile import MAIN_FIGURE, TIMING_STAGE, PipelineConfig, build_stages
from workbench.pipeline.runner import stage_identities, stage_order
from workbench.report.curves import method_label, success_curves, summary_table
from workbench.report.figures import success_figure
from workbench.report.tables import markdown_table, plain_markdown_table, timing_table
from workbench.tracking import STAGE_TAG, Tracker, redacted

MAIN_FIGURE_FILE = "success"


def report_folder(home: Home, experiment: str) -> Path:
    """Where a report of ``experiment`` is written under the home."""
    return home.root / "reports" / experiment.replace("/", "_")


def write_report(
    folder: Path,
    experiment: str,
    figures: Mapping[str, pd.DataFrame],
    timing: Mapping[str, float] | None = None,
) -> dict[str, Path]:
    """Writes ``curves.csv``, ``summary.csv``, a PNG and an SVG per figure (the main one as
    ``success``), ``timing.csv`` when timed, and ``report.md`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    sections, curves, summaries = [f"# {experiment}\n"], [], []
    for name, figure_curves in figures.items():
        if figure_curves.empty:
            continue
        stem = MAIN_FIGURE_FILE if name == MAIN_FIGURE else name
        png, _ = success_figure(figure_curves, folder / stem)
        written[f"figure/{name}"] = png
        summary = summary_table(figure_curves)
        title = "Test success" if name == MAIN_FIGURE else f"Experiment `{name}`"
        sections.append(
            f"## {title}\n\n![{name}]({png.name})\n\n"
            f"Mean over seeds [95 % bootstrap interval].\n\n{markdown_table(summary)}\n"
        )
        curves.append(figure_curves.assign(figure=name))
        summaries.append(summary.assign(figure=name))
    if not curves:
        raise WorkbenchInputError(f"experiment '{experiment}' has no task-run curves to report")
    written["curves"] = folder / "curves.csv"
    written["summary"] = folder / "summary.csv"
    pd.concat(curves).to_csv(written["curves"], index=False)
    pd.concat(summaries).to_csv(written["summary"], index=False)
    if timing:
        table = timing_table(timing)
        written["timing"] = folder / "timing.csv"
        table.to_csv(written["timing"], index=False)
        sections.append(
            "## Planning time against the branching factor\n\n"
            "Seconds of look-ahead search per 50-step episode (planning whenever no skill runs), "
            f"on the fitted skill models, beside the paper's.\n\n{plain_markdown_table(table)}\n"
        )
    written["report"] = folder / "report.md"
    written["report"].write_text("\n".join(sections))
    return written


def grid_curves(curves: pd.DataFrame, grids: Mapping[str, object]) -> dict[str, pd.DataFrame]:
    """The curves of each grid (``RunGrid``-like: tasks, methods, skill_sets, seeds)."""
    from workbench.explore import SKILL_METHODS

    figures = {}
    for name, grid in grids.items():
        labels = {
            method_label({"method": method, "skill_set": skill_set})
            for method in grid.methods
            for skill_set in (grid.skill_sets if method in SKILL_METHODS else [None])
        }
        figures[name] = curves[
            curves["task"].isin(grid.tasks)
            & curves["method"].isin(labels)
            & curves["seed"].isin(grid.seeds)
        ]
    return figures


def cached_task_runs(
    home: Home, config: PipelineConfig, tracker: Tracker
) -> dict[str, tuple[str, dict[str, str]]]:
    """The profile's task runs finished in the home's stage cache, by identity: the run that
    produced each (when this tracking store holds it) and the stage's tags."""
    stages = build_stages(config)
    identities = stage_identities(stage_order(stages))
    runs = {}
    for stage in stages:
        folder = StageFolder(home.stages, identities[stage.name])
        if stage.name.startswith("train/") and folder.is_finished():
            run_id = folder.manifest().get("run_id")
            if run_id and tracker.run_exists(run_id):
                runs[folder.identity] = (run_id, {k: str(v) for k, v in stage.tags.items()})
    return runs


def build_report(home: Home, config: PipelineConfig) -> dict[str, Path]:
    """``reports/<experiment>/`` under the home, from MLflow alone, for a ``PipelineConfig``:
    every finished task run of its experiment that belongs to one of its grids, and the
    latest finished timing stage's figures."""
    if not home.has_tracking_store():
        raise WorkbenchInputError(
            f"experiment '{config.experiment}' holds no finished task runs: {home.root} "
            "holds no runs at all"
        )
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    curves = success_curves(tracker, config.experiment, cached_task_runs(home, config, tracker))
    if curves.empty:
        raise WorkbenchInputError(
            f"experiment '{config.experiment}' holds no finished task runs in "
            f"{redacted(home.tracking_uri)}"
        )
    timed = [
        run
        for run in tracker.finished_runs(config.experiment, STAGE_TAG)
        if run.data.tags[STAGE_TAG] == TIMING_STAGE
    ]
    timing = max(timed, key=lambda run: run.info.start_time).data.metrics if timed else None
    folder = report_folder(home, config.experiment)
    return write_report(folder, config.experiment, grid_curves(curves, config.grids()), timing)

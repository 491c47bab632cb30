"""The report of a profile: per figure (the main grid, and each further grid such as the
skill-set or high-wall experiment) the success plot and the summary table, and where HERLASE
runs logged it the look-ahead's model error per epoch; the timing table; every curve as CSV.
Written by the pipeline's `report` stage from exactly its task runs, and by `workbench report
PROFILE` (``workbench.pipeline.report``) from what MLflow holds."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from pathlib import Path

import pandas as pd

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.report import MAIN_FIGURE
from workbench.report.comparison import (
    LEADER,
    comparison_table,
    leader_table,
    markdown_comparison,
    markdown_ordering,
    ordering_table,
    skill_set_table,
)
from workbench.report.curves import per_seed_summary, summary_table
from workbench.report.draws import markdown_draws
from workbench.report.figures import MODEL_ERROR_AXIS, curve_figure, draw_aggregates, save_figure
from workbench.report.statistics import MIN_SEEDS, SIGNIFICANCE
from workbench.report.tables import (
    SEEDS_NOTE,
    by_start_table,
    markdown_table,
    plain_markdown_table,
    results_table,
    timing_table,
)
from workbench.run_config import SKILL_SETS

MAIN_FIGURE_FILE = "success"
AGGREGATE_FIGURE_FILE = "aggregate"
AGGREGATE_NOTE = (
    "Across the tasks, rliable's way (Agarwal et al. 2021): each line's IQM of the final test "
    "success over every seed of every task that it ran, the performance profile (the fraction "
    "of those runs above each success) and HERLASE's probability of improvement over each "
    "other line, averaged over the tasks; every interval and band a 95 % stratified bootstrap "
    "with the tasks as strata. Below 5 seeds a task they cover less than 95 % (docs/"
    "reproduction.md), and where every seed of one line beats every seed of the other on each "
    "task the interval of P(improvement) is a single value."
)
"""The main grid's figure (``success.png``, ``.svg``, ``.pdf``)."""


def report_folder(home: Home, experiment: str) -> Path:
    """Where a report of ``experiment`` is written under the home."""
    return home.root / "reports" / experiment.replace("/", "_")


REPORT_FILES = {
    "report": "report.md",
    "curves": "curves.csv",
    "summary": "summary.csv",
    "comparison": "comparison.csv",
    "timing": "timing.csv",
    "by_start": "by-start.csv",
    "left_out": "left-out.csv",
    "ordering": "ordering.csv",
    "draws": "draws.csv",
}
"""The files a report writes into its folder, by their key in ``write_report``'s result,
beside its figures (``FIGURE_SUFFIXES``)."""
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
SKILL_SET_COMPARISON = (
    "Each line of another skill set against the same line with K1 on the same task (the "
    "paper's Experiment 2: K1 the fastest, K2 slower on Pick and Move, K3 on Put A inside B)"
)
"""The heading of ``skill_set_table``'s rows in the report."""


def write_report(
    folder: Path,
    experiment: str,
    figures: Mapping[str, pd.DataFrame],
    timing: Mapping[str, float] | None = None,
    by_start: pd.DataFrame | None = None,
    left_out: pd.DataFrame | None = None,
    planned: Mapping[str, Collection[str]] | None = None,
    draws: tuple[pd.DataFrame, int] | None = None,
) -> dict[str, Path]:
    """Writes ``curves.csv``, ``summary.csv``, ``comparison.csv`` (each method against HER,
    HERLASE against each other method, where a task ran both, and each line of another skill
    set against its K1 line, ``skill_set_table``; column ``table``), a PNG and an
    SVG per figure (the main one as ``success``), ``timing.csv`` when timed, ``by-start.csv``
    when given (``success_by_start``'s rows, and then ``results_table`` first in the report),
    ``ordering.csv`` and its section after the results (``ordering_table``: the paper's
    ordering judged per task of the main figure against every line ``planned`` there, by
    default the lines that ran, final success from the table where evaluated by start),
    ``left-out.csv`` and a paragraph after the title naming the cells of
    ``left_out`` (the experiment's runs of another config: ``report_runs``' second) when there
    are any, ``draws.csv`` and its section after the results when ``draws`` is given (by-start
    rows of several skill-library draws with a ``draw`` column, and the profile's own draw:
    ``workbench.report.draws``), and ``report.md`` into ``folder``; what an earlier report
    wrote there goes first, so that no file of another selection of runs (a comparison, a
    figure) stays beside this one."""
    folder.mkdir(parents=True, exist_ok=True)
    for earlier in folder.iterdir():  # the report's own files; any other file stays
        if earlier.name in REPORT_FILES.values() or earlier.suffix in FIGURE_SUFFIXES:
            earlier.unlink()
    written: dict[str, Path] = {}
    opening: list[str] = []  # what follows the title: left out, results, the ordering
    sections: list[str] = []
    curves, summaries = [], []
    main_summary: pd.DataFrame | None = None
    main_led: pd.DataFrame | None = None
    comparisons: list[pd.DataFrame] = []
    for name, figure_curves in figures.items():
        if figure_curves.empty:
            continue
        stem = MAIN_FIGURE_FILE if name == MAIN_FIGURE else name
        png, *_ = curve_figure(figure_curves, folder / stem)
        written[f"figure/{name}"] = png
        summary = summary_table(figure_curves)
        if name == MAIN_FIGURE:
            main_summary = summary
        title = "Test success" if name == MAIN_FIGURE else f"Experiment `{name}`"
        sections.append(
            f"## {title}\n\n![{name}]({png.name})\n\n{SEEDS_NOTE}\n\n{markdown_table(summary)}\n"
        )
        figure_seeds = per_seed_summary(figure_curves)
        compared = comparison_table(figure_seeds)
        if not compared.empty:
            sections.append(
                "Each method against HER on the same task: the difference of the means and the "
                "probability of improvement (rliable's: over every pair of a seed of each, how "
                "often the method's figure is the higher; 0.5: no difference), each [95 % "
                f"interval, each side's seeds resampled on their own, from {MIN_SEEDS} seeds a "
                "side], and p, the exact one-sided permutation test's of the method ahead of "
                "HER (at 3 seeds a side at least 1/20 = 0.05).\n\n"
                f"{markdown_comparison(compared)}\n"
            )
            comparisons.append(compared.assign(figure=name, table="against_her"))
        if name == MAIN_FIGURE:
            leader = f"{LEADER}-{next(iter(SKILL_SETS))}"
            aggregates = draw_aggregates(figure_seeds, "final", leader)
            if aggregates is not None:
                png, *_ = save_figure(aggregates, folder / AGGREGATE_FIGURE_FILE)
                written["figure/aggregate"] = png
                sections.append(f"![across the tasks]({png.name})\n\n{AGGREGATE_NOTE}\n")
        led = leader_table(figure_seeds)
        if name == MAIN_FIGURE:
            main_led = led
        if not led.empty:
            sections.append(
                "HERLASE against each other line on the same task (the paper's ordering: "
                f"HERLASE first; it holds on a task where each p is below {SIGNIFICANCE}), as "
                f"above.\n\n{markdown_comparison(led)}\n"
            )
            comparisons.append(led.assign(figure=name, table="herlase_against"))
        by_skill_set = skill_set_table(figure_seeds)
        if not by_skill_set.empty:
            sections.append(
                f"{SKILL_SET_COMPARISON}, as above.\n\n{markdown_comparison(by_skill_set)}\n"
            )
            comparisons.append(by_skill_set.assign(figure=name, table="against_first_skill_set"))
        with_model_error = figure_curves[figure_curves["model_error_m"].notna()]
        if not with_model_error.empty:
            png, *_ = curve_figure(
                with_model_error, folder / f"{stem}_model_error", MODEL_ERROR_AXIS
            )
            written[f"figure/{name}/model_error"] = png
            sections.append(
                f"![{name}: model error]({png.name})\n\nThe look-ahead's model error: how far "
                "(cm) the object ended from where T predicted, over each epoch's executed skill "
                "calls, mean over seeds (band: 95 % stratified bootstrap, from "
                f"{MIN_SEEDS} seeds).\n"
            )
        curves.append(figure_curves.assign(figure=name))
        summaries.append(summary.assign(figure=name))
    if not curves:
        raise WorkbenchInputError(f"experiment '{experiment}' has no task-run curves to report")
    written["curves"] = folder / REPORT_FILES["curves"]
    written["summary"] = folder / REPORT_FILES["summary"]
    pd.concat(curves).to_csv(written["curves"], index=False)
    pd.concat(summaries).to_csv(written["summary"], index=False)
    if comparisons:
        written["comparison"] = folder / REPORT_FILES["comparison"]
        pd.concat(comparisons).to_csv(written["comparison"], index=False)
    if timing:
        table = timing_table(timing)
        written["timing"] = folder / REPORT_FILES["timing"]
        table.to_csv(written["timing"], index=False)
        sections.append(
            "## Planning time against the branching factor\n\n"
            "Seconds of look-ahead search per 50-step episode (planning whenever no skill runs), "
            f"on the fitted skill models, beside the paper's.\n\n{plain_markdown_table(table)}\n"
        )
    final_led: pd.DataFrame | None = None
    if by_start is not None and not by_start.empty:
        written["by_start"] = folder / REPORT_FILES["by_start"]
        by_start.to_csv(written["by_start"], index=False)
        episodes = ", ".join(str(n) for n in sorted(by_start["episodes"].unique()))
        if main_summary is not None:
            opening.append(
                "## Results\n\n"
                f"The final policies of the main figure's runs, each on {episodes} fresh "
                "episodes from each start; beside them the logged test success curve's area "
                f"and the epochs it took to reach 0.5 (the tables below). {SEEDS_NOTE}\n\n"
                f"{plain_markdown_table(results_table(main_summary, by_start))}\n\n"
                "The same policies and episodes under the paper's test: there an episode "
                "ends at its first success (the paper's and its code's done on success), so "
                "an episode counts as solved if the task's test held at any step; above, as "
                "the HER baselines score, at the last step (as the logged curves are).\n\n"
                f"{plain_markdown_table(results_table(main_summary, by_start, 'solved_once'))}"
                "\n",
            )
        sections.append(
            "## Test success by start\n\n"
            f"Each final policy on {episodes} fresh training-variant episodes starting with "
            "the object on the table, and as many starting with it in hand "
            "(`in_hand_probability` 0 and 1); on a task without in-hand starts (Take A out of "
            f"B), from its own (each row in by-start.csv).\n\n"
            f"{plain_markdown_table(by_start_table(by_start))}\n"
        )
        per_seed = by_start.pivot_table(
            index=["task", "method", "seed"], columns="start", values="success"
        ).reset_index()
        starts = list(by_start["start"].unique())
        final_led = leader_table(per_seed, starts)
        for compared, against in (
            (comparison_table(per_seed, starts), "Each method's final policies against HER's"),
            (final_led, "HERLASE's final policies against each other line's"),
            (skill_set_table(per_seed, starts), f"{SKILL_SET_COMPARISON}: the final policies"),
        ):
            if not compared.empty:
                sections.append(
                    f"{against} by start, as above.\n\n{markdown_comparison(compared)}\n"
                )
    if main_led is not None:
        if planned is None:
            ran = figures[MAIN_FIGURE].groupby("task")["method"].unique()
            planned = {task: set(methods) for task, methods in ran.items()}
        ordering = ordering_table(main_led, final_led, planned)
        written["ordering"] = folder / REPORT_FILES["ordering"]
        ordering.to_csv(written["ordering"], index=False)
        opening.append(ordering_section(ordering, final_led is not None))
    if draws is not None and not draws[0].empty:
        written["draws"] = folder / REPORT_FILES["draws"]
        draws[0].to_csv(written["draws"], index=False)
        opening.append(markdown_draws(*draws))
    if left_out is not None and not left_out.empty:
        written["left_out"] = folder / REPORT_FILES["left_out"]
        left_out.to_csv(written["left_out"], index=False)
        opening.insert(0, left_out_paragraph(left_out))
    written["report"] = folder / REPORT_FILES["report"]
    written["report"].write_text("\n".join([f"# {experiment}\n", *opening, *sections]))
    return written


def ordering_section(ordering: pd.DataFrame, from_starts: bool) -> str:
    """The paper's ordering, task by task: ``ordering_table``'s verdicts and what they rest on."""
    final = (
        "final success from the final policies' table starts (Take A out of B: its own)"
        if from_starts
        else "final success at the logged last epoch"
    )
    return (
        "## The paper's ordering, task by task\n\n"
        "The paper's claim: HERLASE first, in final success and in area under the curve. It "
        "holds on a task where, against every other line the profile plans there, the exact "
        f"one-sided permutation p of HERLASE ahead is below {SIGNIFICANCE} in both ({final}; "
        "the logged curve's area). At 3 seeds a side that p is at least 1/20 = 0.05 (every "
        'HERLASE seed above every seed of the other line): such a task is "not settled at 3 '
        'seeds". It does not hold where a line is ahead of HERLASE with p below '
        f"{SIGNIFICANCE}; a planned line with no run leaves the task not judged. Beside each "
        "line HERLASE is not significantly ahead of: who is ahead, by how much, "
        "P(improvement) and p (each pair in the tables below).\n\n"
        f"{too_few_seeds(ordering)}{markdown_ordering(ordering)}\n"
    )


def too_few_seeds(ordering: pd.DataFrame) -> str:
    """A line above the verdicts where no comparison's seeds can reach significance at all
    (the least p of a split of a and b seeds is 1 / C(a + b, a)): then "not settled" says which
    way the lines lie, not that HERLASE failed."""
    reachable = ordering["least p"].dropna()
    if reachable.empty or reachable.min() < SIGNIFICANCE:
        return ""
    return (
        f"**Too few seeds for a verdict:** the smallest one-sided p these seeds allow is "
        f"{reachable.min():.3g}, not below {SIGNIFICANCE}; the rows say which way each line "
        "lies. A verdict needs 4 seeds a side or more (`seeds=[0,1,2,3]`).\n\n"
    )


def left_out_paragraph(left_out: pd.DataFrame) -> str:
    """What the report leaves out: the experiment's finished runs of another config, their
    cells by task and line."""
    cells = "; ".join(
        f"{task.removeprefix('workbench/')} {method} seed{'s' if len(g) > 1 else ''} "
        + ", ".join(str(seed) for seed in sorted(g["seed"]))
        for (task, method), g in left_out.groupby(["task", "method"])
    )
    return (
        f"**Left out**: {len(left_out)} finished task run(s) of this experiment of another "
        "config than the profile's now (an earlier profile or code: their stage identities "
        f"are none of its runs'), listed in {REPORT_FILES['left_out']}: {cells}.\n"
    )

"""The report's tables as markdown, each figure with its interval."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from workbench.report.statistics import MIN_SEEDS, aggregates_with_intervals, seed_values

SEEDS_NOTE = (
    f"From {MIN_SEEDS} seeds a figure is the IQM or the mean over seeds [95 % stratified "
    "bootstrap interval, rliable's], n = the seeds; below, the mean, each seed's value and "
    "their range, which is not an interval: at 3 seeds a nominal 95 % interval covers the true "
    'mean about 3 times in 4 (docs/reproduction.md, "How to read the numbers").'
)
"""What the report's seed-aggregated cells are, said above each table of them."""

COLUMNS = {
    "final": "final success (mean)",
    "final_iqm": "final success (IQM)",
    "last3": "last 3 epochs",
    "epochs_to_0.5": "epochs to 0.5",
    "epochs_to_0.8": "epochs to 0.8",
    "auc": "area under curve",
}


def with_interval(
    value: float,
    low: float,
    high: float,
    digits: int = 2,
    per_seed: str | None = None,
    sign: str = "",
    seeds: int | None = None,
) -> str:
    """``value [low, high]`` (``, n = seeds`` when given); with no interval (NaN: under
    ``MIN_SEEDS`` seeds) ``value (per_seed)``, or the value alone when ``per_seed`` is None;
    ``sign="+"`` signs all three."""
    text = f"{value:{sign}.{digits}f}"
    if not math.isnan(low):
        count = f", n = {seeds}" if seeds is not None else ""
        return f"{text} [{low:{sign}.{digits}f}, {high:{sign}.{digits}f}]{count}"
    return f"{text} ({per_seed})" if per_seed is not None else text


def _cell(row: pd.Series, column: str) -> str:
    """A figure [its 95 % interval, n = seeds]; with no interval (under ``MIN_SEEDS`` seeds)
    each seed's value and their range instead, in parentheses, and no IQM (at 3 seeds it is
    the mean)."""
    value = row[column]
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "never"
    figure = column.removesuffix("_iqm")
    if column != figure and row["seeds"] < MIN_SEEDS:
        return f"n < {MIN_SEEDS}"
    digits = 1 if figure.startswith("epochs_to") else 2
    per_seed = row[f"{figure}_per_seed"] if row["seeds"] > 1 and column == figure else None
    low, high = row[f"{column}_low"], row[f"{column}_high"]
    text = with_interval(value, low, high, digits, per_seed, seeds=int(row["seeds"]))
    if figure.startswith("epochs_to"):
        text += f" ({row[f'{figure}_reached']}/{row['seeds']})"
    return text


def markdown_table(summary: pd.DataFrame) -> str:
    """Rows (task, method); each figure's mean or IQM over seeds [95 % stratified bootstrap
    interval, n], from ``MIN_SEEDS`` seeds, or the mean (each seed's value; the range) and no
    IQM below; epochs-to-threshold over the seeds that got there (count in brackets)."""
    header = ["task", "method", "seeds", *COLUMNS.values()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, row in summary.iterrows():
        cells = [row["task"].removeprefix("workbench/"), row["method"], str(row["seeds"])]
        cells += [_cell(row, column) for column in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


TIMING_FIELDS = {
    "max_height": "H",
    "seconds_per_episode": "plan s/episode",
    "nodes_per_search": "nodes/search",
    "searches_per_episode": "searches/episode",
    "pruned_fraction": "pruned",
    "nodes_per_second": "nodes/s",
    "episode_ratio": "episode time / eps-greedy",
    "paper_seconds_per_episode": "paper s/episode",
}


def timing_metrics(branching: Mapping[str, Mapping[str, float | None]]) -> dict[str, float]:
    """``bench_search``'s rows per branching factor as metrics ``timing/B<b>/<field>``."""
    return {
        f"timing/B{b}/{field}": float(value)
        for b, row in branching.items()
        for field, value in row.items()
        if value is not None
    }


def timing_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """The timing stage's metrics (``timing/B<b>/<field>``) as one row per branching factor."""
    rows: dict[int, dict[str, float]] = {}
    for key, value in metrics.items():
        prefix, _, field = key.partition("/B")[2].partition("/")
        if key.startswith("timing/B") and field in TIMING_FIELDS:
            rows.setdefault(int(prefix), {})[TIMING_FIELDS[field]] = value
    return pd.DataFrame([{"B": b, **row} for b, row in sorted(rows.items())])


def plain_markdown_table(table: pd.DataFrame) -> str:
    """Any table as markdown, floats to three significant digits."""
    lines = ["| " + " | ".join(map(str, table.columns)) + " |", "|" + "---|" * len(table.columns)]
    for row in table.itertuples(index=False):
        cells = (f"{v:.3g}" if isinstance(v, float) else str(v) for v in row)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def by_start_table(rows: pd.DataFrame) -> pd.DataFrame:
    """Per (task, method): each seed's success from each start (seeds in order) and the mean,
    from ``success_by_start``'s rows."""
    table = []
    for (task, method), group in rows.groupby(["task", "method"], sort=True):
        row: dict[str, object] = {
            "task": task.removeprefix("workbench/"),
            "method": method,
            "seeds": group["seed"].nunique(),
        }
        for start in rows["start"].unique():  # in the order evaluated
            runs = group[group["start"] == start].sort_values("seed")
            row[f"{start}, per seed"] = " / ".join(f"{v:.3f}" for v in runs["success"])
            row[f"{start}, mean"] = f"{runs['success'].mean():.3f}" if len(runs) else ""
        table.append(row)
    return pd.DataFrame(table)


def results_table(
    summary: pd.DataFrame, by_start: pd.DataFrame, figure: str = "success"
) -> pd.DataFrame:
    """The report's first table, as rl-baselines3-zoo gives one: per (task, method) of the main
    figure, the final policies' success from each start (``success_by_start``'s rows,
    ``seeds_cell``'s), beside the logged curve's area and epochs to 0.5 (``summary_table``'s).
    ``figure`` is the rows' column scored: ``success`` (at the last step) or ``solved_once``
    (the paper's test; a run with no such figure is not evaluated there). The logged curve
    is scored at the last step, so only ``success``'s table carries its columns."""
    table = []
    for _, row in summary.iterrows():
        starts = set(by_start[by_start["task"] == row["task"]]["start"])
        runs = by_start[(by_start["task"] == row["task"]) & (by_start["method"] == row["method"])]
        cells: dict[str, object] = {
            "task": row["task"].removeprefix("workbench/"),
            "method": row["method"],
            "seeds": row["seeds"],
        }
        for start in by_start["start"].unique():  # in the order evaluated
            values = runs[runs["start"] == start].sort_values("seed")[figure].to_numpy(float)
            values = values[~np.isnan(values)]
            # blank: a start the task has not (Take A out of B has no table or in-hand start)
            cells[start] = seeds_cell(values) if start in starts or not starts else ""
        if figure == "success":
            cells[COLUMNS["auc"]] = _cell(row, "auc")
            cells[COLUMNS["epochs_to_0.5"]] = _cell(row, "epochs_to_0.5")
        table.append(cells)
    return pd.DataFrame(table)


def seeds_cell(values: np.ndarray) -> str:
    """A figure over seeds at the strength they give: from ``MIN_SEEDS`` seeds the IQM with
    its 95 % stratified bootstrap interval and the count (``IQM 0.57 [0.38, 0.69], n = 5``);
    below, the mean, each seed's value and the range (``mean 0.57 (0.700 / 0.150 / 0.860;
    range 0.150 to 0.860)``)."""
    if len(values) == 0:
        return "not evaluated"
    if len(values) < MIN_SEEDS:
        per_seed = seed_values(values, 3) if len(values) > 1 else None
        return "mean " + with_interval(float(np.mean(values)), math.nan, math.nan, 2, per_seed)
    estimates = aggregates_with_intervals(values)
    iqm = with_interval(estimates["iqm"], estimates["iqm_low"], estimates["iqm_high"], 2)
    return f"IQM {iqm}, n = {len(values)}"

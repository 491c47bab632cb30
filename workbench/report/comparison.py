"""Each method against the baseline on the same task: is the difference more than the seeds'?

With a few seeds per cell a difference of means says little on its own. Beside it the report
gives the probability of improvement of Agarwal et al. (2021, "Deep RL at the edge of the
statistical precipice", rliable's): over every pair of one seed of the method and one of the
baseline, how often the method's figure is the higher (ties count half; 0.5 is no
difference). Both come with 95 % intervals where each side has ``MIN_SEEDS`` seeds, each side
resampled on its own (``workbench.report.statistics.compare``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from workbench.report.statistics import compare

BASELINE = "her"
"""The paper's baseline: every other method is compared with it."""
LEADER = "herlase"
"""The paper's method (its labels: ``herlase-K1``, ...): its ordering claim puts it against
every other line."""
COMPARED = {"final": "final", "last3": "last 3 epochs", "auc": "area under curve"}
"""Per-seed figures compared (``per_seed_summary``'s columns) and their names."""


def comparison_table(
    runs: pd.DataFrame, figures: list[str] | None = None, baseline: str = BASELINE
) -> pd.DataFrame:
    """Per task and method other than ``baseline`` (on tasks that ran it), from per-seed
    ``runs`` (task, method, seed and a column per figure: ``per_seed_summary``'s, or the
    final policies' success by start): the seeds of each side and, per figure (default
    ``COMPARED``), ``compare``'s difference of the means and probability of improvement with
    their intervals. Empty where no task ran the baseline beside another method."""
    rows = []
    for task, group in runs.groupby("task"):
        theirs = group[group["method"] == baseline]
        if theirs.empty:
            continue
        for method, ours in group[group["method"] != baseline].groupby("method"):
            rows.append(_compared(task, method, ours, baseline, theirs, figures))
    return pd.DataFrame(rows)


def leader_table(runs: pd.DataFrame, figures: list[str] | None = None) -> pd.DataFrame:
    """``comparison_table``'s rows the other way round: per task, HERLASE (each of its skill
    sets' labels) against every other method that ran there (the paper's ordering: HERLASE
    first). Empty where no task ran HERLASE beside another method."""
    rows = []
    for task, group in runs.groupby("task"):
        leaders = group[group["method"].str.startswith(f"{LEADER}-")]
        for leader, ours in leaders.groupby("method"):
            for method, theirs in group[group["method"] != leader].groupby("method"):
                if not str(method).startswith(f"{LEADER}-"):
                    rows.append(_compared(task, leader, ours, method, theirs, figures))
    return pd.DataFrame(rows)


def _compared(
    task: str,
    method: str,
    ours: pd.DataFrame,
    baseline: str,
    theirs: pd.DataFrame,
    figures: list[str] | None,
) -> dict[str, object]:
    """One row: ``method``'s seeds (``ours``) against ``baseline``'s (``theirs``)."""
    row: dict[str, object] = {
        "task": task,
        "method": method,
        "baseline": baseline,
        "seeds": len(ours),
        "baseline_seeds": len(theirs),
    }
    for column in figures or list(COMPARED):
        x, y = ours[column].to_numpy(float), theirs[column].to_numpy(float)
        if not (np.isfinite(x).any() and np.isfinite(y).any()):
            continue  # a figure this task has not (its start, by start): blank in the table
        for key, value in compare(x, y).items():
            row[f"{column}_{key}"] = value
    return row


def markdown_comparison(table: pd.DataFrame) -> str:
    """The comparison as markdown: per figure, the difference of the means and the
    probability of improvement, each [95 % interval] where both sides have enough seeds."""
    figures = [c.removesuffix("_difference") for c in table.columns if c.endswith("_difference")]
    header = ["task", "method", "against", "seeds"]
    for column in figures:
        name = COMPARED.get(column, column)
        header += [f"{name}: difference", f"{name}: P(improvement)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, row in table.iterrows():
        cells = [
            row["task"].removeprefix("workbench/"),
            row["method"],
            row["baseline"],
            f"{row['seeds']} / {row['baseline_seeds']}",
        ]
        for column in figures:
            if pd.isna(row[f"{column}_difference"]):
                cells += ["", ""]
                continue
            for key, sign in (("difference", "+"), ("p_improvement", "")):
                low, high = row[f"{column}_{key}_low"], row[f"{column}_{key}_high"]
                interval = "" if np.isnan(low) else f" [{low:{sign}.2f}, {high:{sign}.2f}]"
                cells.append(f"{row[f'{column}_{key}']:{sign}.2f}{interval}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

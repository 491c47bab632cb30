"""Each method against the baseline on the same task: is the difference more than the seeds'?

With a few seeds per cell a difference of means says little on its own. Beside it the report
gives the probability of improvement of Agarwal et al. (2021, "Deep RL at the edge of the
statistical precipice", rliable's): over every pair of one seed of the method and one of the
baseline, how often the method's figure is the higher (ties count half; 0.5 is no
difference). Both come with 95 % intervals where each side has ``MIN_SEEDS`` seeds, each side
resampled on its own (``workbench.report.statistics.compare``).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping

import numpy as np
import pandas as pd

from workbench.report.statistics import compare
from workbench.report.tables import with_interval
from workbench.run_config import split_method_label
from workbench.skills.library import SKILL_SETS

BASELINE = "her"
"""The paper's baseline: every other method is compared with it."""
LEADER = "herlase"
"""The paper's method (its labels: ``herlase-K1``, ...): its ordering claim puts it against
every other line."""
COMPARED = {"final": "final", "last3": "last 3 epochs", "auc": "area under curve"}
"""Per-seed figures compared (``per_seed_summary``'s columns) and their names."""
ORDERING_COLUMNS = ["task", "method", "lines", "verdict", "where not"]
"""``ordering_table``'s columns."""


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


def skill_set_table(runs: pd.DataFrame, figures: list[str] | None = None) -> pd.DataFrame:
    """Per task, each skill-based line of another skill set against the same line with the
    first skill set (``herlase-K2`` against ``herlase-K1``): the paper's Experiment 2 claims
    K1 the fastest. ``runs`` and the rows as ``comparison_table``'s. Empty where no task ran
    one line with two skill sets."""
    first, *others = SKILL_SETS
    rows = []
    for task, group in runs.groupby("task"):
        lines = {str(label): seeds for label, seeds in group.groupby("method")}
        for label, ours in lines.items():
            name, skill_set = split_method_label(label)
            baseline = f"{name}-{first}"
            if skill_set in others and baseline in lines:
                rows.append(_compared(task, label, ours, baseline, lines[baseline], figures))
    return pd.DataFrame(rows)


def ordering_table(
    led: pd.DataFrame,
    final_led: pd.DataFrame | None = None,
    planned: Mapping[str, Collection[str]] | None = None,
) -> pd.DataFrame:
    """The paper's ordering claim judged per task and HERLASE line: it holds where, against
    every other line of the task, the 95 % interval of the probability of improvement lies
    above 0.5 both in final success and in area under the curve. ``led``: ``leader_table``'s
    rows of the logged curves (their ``final`` and ``auc``); ``final_led``, when given, its
    rows of the final policies' success by start, whose first start a task has (from the
    table, or Take A out of B's own) then stands for final success. Where it does not hold,
    ``where not`` says which line is ahead, by how much, and with what probability. A task is
    not judged for a HERLASE line where a pair lacks intervals (fewer seeds than
    ``MIN_SEEDS`` a side), where a line ``planned`` there (per task, the labels the figure's
    grid plans) has no run, or where the HERLASE line did not run beside another line."""
    planned = planned or {}
    rows = []
    pairs = led.groupby(["task", "method"], sort=True) if not led.empty else []
    for (task, leader), group in pairs:
        failed, unjudged = [], []
        for _, row in group.iterrows():
            final = _final_figure(final_led, task, leader, row["baseline"])
            checks = [
                final or ("final success (logged last epoch)", row, "final"),
                ("area under curve", row, "auc"),
            ]
            for name, source, column in checks:
                if np.isnan(source[f"{column}_p_improvement_low"]):
                    unjudged.append(
                        f"{row['baseline']} ({row['seeds']} / {row['baseline_seeds']} seeds)"
                    )
                elif source[f"{column}_p_improvement_low"] <= 0.5:
                    failed.append(_behind(row["baseline"], name, source, column))
        ran = set(group["baseline"])
        unjudged += [
            f"{line} (no run)"
            for line in sorted(planned.get(task, ()))
            if line not in ran and not line.startswith(f"{LEADER}-")
        ]
        verdict = "does not hold" if failed else "not judged" if unjudged else "holds"
        rows.append(
            {
                "task": task,
                "method": leader,
                "lines": len(ran),
                "verdict": verdict,
                "where not": "; ".join(failed or list(dict.fromkeys(unjudged))),
            }
        )
    judged = {(row["task"], row["method"]) for row in rows}
    for task, lines in sorted(planned.items()):
        leaders = sorted(line for line in lines if line.startswith(f"{LEADER}-")) or [LEADER]
        rows += [
            {
                "task": task,
                "method": leader,
                "lines": 0,
                "verdict": "not judged",
                "where not": "it did not run beside another line",
            }
            for leader in leaders
            if (task, leader) not in judged
        ]
    return pd.DataFrame(rows, columns=ORDERING_COLUMNS).sort_values("task", kind="stable")


def _final_figure(
    final_led: pd.DataFrame | None, task: str, leader: str, baseline: str
) -> tuple[str, pd.Series, str] | None:
    """Final success from the first start the task was evaluated from, as ``ordering_table``'s
    check (name, row, column); None without by-start rows for the pair."""
    if final_led is None or final_led.empty:
        return None
    pair = final_led[
        (final_led["task"] == task)
        & (final_led["method"] == leader)
        & (final_led["baseline"] == baseline)
    ]
    if pair.empty:
        return None
    row = pair.iloc[0]
    for column in (
        c.removesuffix("_difference") for c in pair.columns if c.endswith("_difference")
    ):
        if pd.notna(row[f"{column}_difference"]):
            start = column if column.startswith("from ") else f"from {column}"
            return f"final success {start}", row, column
    return None


def _behind(baseline: str, name: str, row: pd.Series, column: str) -> str:
    """Where HERLASE is not first against ``baseline`` in a figure: who is ahead, by how
    much [95 % interval], and HERLASE's probability of improvement [interval]."""
    difference = row[f"{column}_difference"]
    low, high = row[f"{column}_difference_low"], row[f"{column}_difference_high"]
    chance = f"P(improvement) {_figure(row, f'{column}_p_improvement')}"
    if difference < 0:
        return (
            f"{baseline} ahead in {name} by {-difference:.2f} [{-high:.2f}, {-low:.2f}], {chance}"
        )
    return (
        f"ahead of {baseline} in {name} by {difference:.2f} [{low:+.2f}, {high:+.2f}], "
        f"within the seeds' spread: {chance}"
    )


def markdown_ordering(table: pd.DataFrame) -> str:
    """``ordering_table`` as markdown, a row per task and HERLASE line."""
    lines = ["| task | method | lines against | verdict | where not |", "|---|---|---|---|---|"]
    for _, row in table.iterrows():
        task = str(row["task"]).removeprefix("workbench/")
        lines.append(
            f"| {task} | {row['method']} | {row['lines']} | {row['verdict']} | {row['where not']} |"
        )
    return "\n".join(lines)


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
            cells.append(_figure(row, f"{column}_difference", "+"))
            cells.append(_figure(row, f"{column}_p_improvement"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figure(row: pd.Series, key: str, sign: str = "") -> str:
    """``row[key]`` with its interval (``key``_low, _high), as ``with_interval`` writes it."""
    return with_interval(row[key], row[f"{key}_low"], row[f"{key}_high"], sign=sign)

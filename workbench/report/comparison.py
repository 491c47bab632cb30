"""Each method against the baseline on the same task: is the difference more than the seeds'?

With a few seeds per cell a difference of means says little on its own. Beside it the report
gives the probability of improvement of Agarwal et al. (2021, "Deep RL at the edge of the
statistical precipice", rliable's): over every pair of one seed of the method and one of the
baseline, how often the method's figure is the higher (ties count half; 0.5 is no
difference). Both come with 95 % intervals where each side has ``MIN_SEEDS`` seeds, each side
resampled on its own (``workbench.report.statistics.compare``), and with the one-sided
permutation test's p of the difference: the exact test over every split of the pooled seeds
(at 3 seeds a side its smallest p is 1/20 = 0.05). A claim holds only where that p is below
``SIGNIFICANCE``.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping

import numpy as np
import pandas as pd

from workbench.report.statistics import SIGNIFICANCE, compare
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
ORDERING_COLUMNS = ["task", "method", "lines", "verdict", "where not", "least p"]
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
    """The paper's ordering claim judged per task and HERLASE line, in final success and in
    area under the curve against every other line of the task:
    - **holds** where each of those one-sided permutation p (HERLASE ahead) is below
      ``SIGNIFICANCE``;
    - **does not hold** where a line is ahead of HERLASE with p below it;
    - **not settled at N seeds** otherwise (at 3 seeds a side p is at least 0.05: every seed
      of HERLASE above every seed of the other line is "not settled");
    - **not judged** where a line ``planned`` there (per task, the labels the figure's grid
      plans) has no run, or where the HERLASE line did not run beside another line.

    ``led``: ``leader_table``'s rows of the logged curves (their ``final`` and ``auc``);
    ``final_led``, when given, its rows of the final policies' success by start, whose first
    start a task has (from the table, or Take A out of B's own) then stands for final
    success. ``where not`` names each line HERLASE is not significantly ahead of: who is
    ahead, by how much, P(improvement) and p; those where every HERLASE seed is above every
    seed of the line (P(improvement) 1, p the least the seeds allow) are counted."""
    planned = planned or {}
    rows = []
    pairs = led.groupby(["task", "method"], sort=True) if not led.empty else []
    for (task, leader), group in pairs:
        behind: list[str] = []
        unsettled: list[str] = []
        unjudged: list[str] = []
        fewest, at_least = math.inf, 0  # at_least: ahead in every pair of seeds, p its least
        least = math.nan  # the smallest p any of the task's pairs could reach
        for _, row in group.iterrows():
            final = _final_figure(final_led, task, leader, row["baseline"])
            checks = [
                final or ("final success (logged last epoch)", row, "final"),
                ("area under curve", row, "auc"),
            ]
            fewest = min(fewest, row["seeds"], row["baseline_seeds"])
            reachable = 1 / math.comb(row["seeds"] + row["baseline_seeds"], row["seeds"])
            least = reachable if math.isnan(least) else min(least, reachable)
            for name, source, column in checks:
                if source[f"{column}_p_ahead"] < SIGNIFICANCE:
                    continue
                if source[f"{column}_p_improvement"] == 1.0:
                    at_least += 1
                    continue
                note = _not_ahead(row, name, source, column)
                (behind if source[f"{column}_p_behind"] < SIGNIFICANCE else unsettled).append(note)
        ran = set(group["baseline"])
        unjudged += [
            f"{line} (no run)"
            for line in sorted(planned.get(task, ()))
            if line not in ran and not line.startswith(f"{LEADER}-")
        ]
        if behind:
            verdict = "does not hold"
        elif unjudged:
            verdict = "not judged"
        elif unsettled or at_least:
            verdict = f"not settled at {fewest:.0f} seed{'' if fewest == 1 else 's'}"
            if at_least:
                unsettled.insert(
                    0,
                    f"ahead in every pair of seeds in {at_least} comparison(s), where p is the "
                    "least the seeds allow",
                )
        else:
            verdict = "holds"
        rows.append(
            {
                "task": task,
                "method": leader,
                "lines": len(ran),
                "verdict": verdict,
                "where not": "; ".join(behind or unjudged or unsettled),
                "least p": least,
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
                "least p": math.nan,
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


def _not_ahead(pair: pd.Series, name: str, row: pd.Series, column: str) -> str:
    """Where HERLASE is not significantly ahead of a line in a figure: who is ahead, by how
    much [95 % interval, from ``MIN_SEEDS`` seeds a side], HERLASE's probability of
    improvement and the one-sided p of the line ahead, with the seeds of each side."""
    baseline, difference = pair["baseline"], row[f"{column}_difference"]
    seeds = f"{pair['seeds']} / {pair['baseline_seeds']} seeds"
    chance = f"P(improvement) {_figure(row, f'{column}_p_improvement')}"
    if difference < 0:
        low, high = -row[f"{column}_difference_high"], -row[f"{column}_difference_low"]
        size = with_interval(-difference, low, high)
        p = row[f"{column}_p_behind"]
        return f"{baseline} ahead in {name} by {size}, {chance}, p = {p:.3g} ({seeds})"
    size = _figure(row, f"{column}_difference")
    p = row[f"{column}_p_ahead"]
    return f"ahead of {baseline} in {name} by {size}, {chance}, p = {p:.3g} ({seeds})"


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
    probability of improvement, each [95 % interval] where both sides have ``MIN_SEEDS``
    seeds, and the one-sided permutation p of the method ahead of the line it is set against."""
    figures = [c.removesuffix("_difference") for c in table.columns if c.endswith("_difference")]
    header = ["task", "method", "against", "seeds"]
    for column in figures:
        name = COMPARED.get(column, column)
        header += [f"{name}: difference", f"{name}: P(improvement)", f"{name}: p"]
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
                cells += ["", "", ""]
                continue
            cells.append(_figure(row, f"{column}_difference", "+"))
            cells.append(_figure(row, f"{column}_p_improvement"))
            cells.append(f"{row[f'{column}_p_ahead']:.3g}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figure(row: pd.Series, key: str, sign: str = "") -> str:
    """``row[key]`` with its interval (``key``_low, _high), as ``with_interval`` writes it."""
    return with_interval(row[key], row[f"{key}_low"], row[f"{key}_high"], sign=sign)

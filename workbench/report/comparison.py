"""Each method against the baseline on the same task: is the difference more than the seeds'?

With two to four seeds per cell a difference of means says little on its own. Beside it the
report gives a 95 % bootstrap interval of the difference (each side's seeds resampled on their
own) and the probability of improvement of Agarwal et al. (2021, "Deep RL at the edge of the
statistical precipice"): over every pair of one seed of the method and one of the baseline, how
often the method's figure is the higher (ties count half). 0.5 is no difference.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from workbench.report.curves import bootstrap_means, per_seed_summary, percentile_interval

BASELINE = "her"
"""The paper's baseline: every other method is compared with it."""
COMPARED = ("final", "auc")
"""Per-seed figures compared (``per_seed_summary``'s columns)."""


def difference_interval(
    method: np.ndarray,
    baseline: np.ndarray,
    level: float = 0.95,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(method) - mean(baseline)."""
    rng = np.random.default_rng(seed)
    ours = bootstrap_means(method, resamples, rng)
    return percentile_interval(ours - bootstrap_means(baseline, resamples, rng), level)


def probability_of_improvement(method: np.ndarray, baseline: np.ndarray) -> float:
    """P(X > Y) + P(X = Y) / 2 over all pairs of a method seed X and a baseline seed Y."""
    pairs = np.subtract.outer(np.asarray(method, float), np.asarray(baseline, float))
    return float((pairs > 0).mean() + 0.5 * (pairs == 0).mean())


def comparison_table(curves: pd.DataFrame, baseline: str = BASELINE) -> pd.DataFrame:
    """Per task and method other than ``baseline`` (on tasks that ran it): the seeds of each
    side and, per figure of ``COMPARED``, the difference of the means, its interval (NaN where
    a side has one seed) and the probability of improvement. Empty where no task ran the
    baseline beside another method."""
    runs = per_seed_summary(curves)
    rows = []
    for task, group in runs.groupby("task"):
        theirs = group[group["method"] == baseline]
        if theirs.empty:
            continue
        for method, ours in group[group["method"] != baseline].groupby("method"):
            row: dict[str, object] = {
                "task": task,
                "method": method,
                "baseline": baseline,
                "seeds": len(ours),
                "baseline_seeds": len(theirs),
            }
            # an interval with one seed on a side says nothing of that side: it is left out
            resampled = min(len(ours), len(theirs)) > 1
            for column in COMPARED:
                x, y = ours[column].to_numpy(float), theirs[column].to_numpy(float)
                low, high = difference_interval(x, y) if resampled else (np.nan, np.nan)
                row[f"{column}_difference"] = float(x.mean() - y.mean())
                row[f"{column}_low"], row[f"{column}_high"] = low, high
                row[f"{column}_p_improvement"] = probability_of_improvement(x, y)
            rows.append(row)
    return pd.DataFrame(rows)


def markdown_comparison(table: pd.DataFrame) -> str:
    """The comparison as markdown: difference [95 % interval, where each side has two seeds
    or more], P(improvement) per figure."""
    header = ["task", "method", "against", "seeds", "final: difference", "P(improvement)"]
    header += ["area under curve: difference", "P(improvement)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, row in table.iterrows():
        cells = [
            row["task"].removeprefix("workbench/"),
            row["method"],
            row["baseline"],
            f"{row['seeds']} / {row['baseline_seeds']}",
        ]
        for column in COMPARED:
            low, high = row[f"{column}_low"], row[f"{column}_high"]
            interval = "" if np.isnan(low) else f" [{low:+.2f}, {high:+.2f}]"
            cells.append(f"{row[f'{column}_difference']:+.2f}{interval}")
            cells.append(f"{row[f'{column}_p_improvement']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

"""The report's tables as markdown, each figure with its interval."""

from __future__ import annotations

import math

import pandas as pd

COLUMNS = {
    "final": "final success",
    "epochs_to_0.5": "epochs to 0.5",
    "epochs_to_0.8": "epochs to 0.8",
    "auc": "area under curve",
}


def _cell(row: pd.Series, column: str) -> str:
    value = row[column]
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "never"
    low, high = row[f"{column}_low"], row[f"{column}_high"]
    text = f"{value:.2f} [{low:.2f}, {high:.2f}]"
    if column.startswith("epochs_to"):
        text = f"{value:.1f} [{low:.1f}, {high:.1f}] ({row[f'{column}_reached']}/{row['seeds']})"
    return text


def markdown_table(summary: pd.DataFrame) -> str:
    """Rows (task, method); mean [95 % bootstrap interval] over seeds; epochs-to-threshold
    over the seeds that got there (count in brackets)."""
    header = ["task", "method", "seeds", *COLUMNS.values()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, row in summary.iterrows():
        cells = [row["task"].removeprefix("workbench/"), row["method"], str(row["seeds"])]
        cells += [_cell(row, column) for column in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

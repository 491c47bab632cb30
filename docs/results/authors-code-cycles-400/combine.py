"""The report of every seed in this folder, from files: seed 0 ran on one machine (session 13;
its home is gone, its curves.csv and evaluate-by-start.jsonl are what is left of it), seeds 1
and 2 on another (session 14, each folder seedN/ written by `workbench report ...
"seeds=[N]" --by-start 40`). With every seed in one home, `workbench report authors-code
experiment=authors-code-cycles-400 train.cycles=400 "seeds=[0,1,2]" --by-start 40` writes the
same files directly.

    python docs/results/authors-code-cycles-400/combine.py
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from workbench.pipeline.by_start import result_figures, start_row
from workbench.report.build import MAIN_FIGURE, write_report

HERE = Path(__file__).parent
SEED0_CURVES = HERE / "seed0-curves.csv"
SEED0_BY_START = HERE / "evaluate-by-start.jsonl"  # seed 0's `workbench evaluate --json` lines
LATER_SEEDS = sorted(HERE.glob("seed[0-9]*/"))


def seed0_by_start() -> pd.DataFrame:
    """Seed 0's evaluations as ``success_by_start`` rows."""
    rows = []
    for line in SEED0_BY_START.read_text().splitlines():
        result = json.loads(line)
        method = "herlase" if result["stage"].startswith("herlase") else "her"
        tags = {"task": result["env"], "method": method, "seed": "0"}
        if method == "herlase":
            tags["skill_set"] = "K1"
        start = "in hand" if result["in_hand_probability"] else "from the table"
        rows.append(start_row(result_figures(result), tags, start, result["identity"]))
    return pd.DataFrame(rows)


def main() -> None:
    curves = pd.concat(
        [pd.read_csv(SEED0_CURVES)] + [pd.read_csv(seed / "curves.csv") for seed in LATER_SEEDS]
    )
    by_start = pd.concat(
        [seed0_by_start()] + [pd.read_csv(seed / "by-start.csv") for seed in LATER_SEEDS]
    )
    write_report(
        HERE,
        "authors-code-cycles-400",
        {MAIN_FIGURE: curves.drop(columns="figure")},
        by_start=by_start,
    )


if __name__ == "__main__":
    main()

"""The skill library as a random factor: a skill-based line's final policies over several
draws of the library (``skills.seed``), each trained on its own fit of the same skills.

A library is one fit of the skills' policies and models; a result on one draw may be the
draw's and not the method's, and a draw chosen after seeing results helps the skill-based
lines alone. Over the draws the report gives, per task and start:
- each draw's seeds (``draw_table``), the profile's own draw marked;
- the one-way random-effects analysis of variance (``library_table``): how much of the spread
  is the library's and how much the seed's, and whether the library is a significant factor
  (F's p); the share also over the draws other than the profile's, which nobody chose;
- every draw's runs pooled against each line without a library on the task
  (``draws_against_table``), with the exact one-sided permutation p (the claim holds where it
  is below ``SIGNIFICANCE``), and the draws whose mean lies below the midpoint of that line's
  and the profile's draw's: a draw that fails where the profile's succeeds.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from workbench.report.statistics import SIGNIFICANCE, compare, random_effects, seed_values
from workbench.report.tables import with_interval
from workbench.run_config import split_method_label

KEYS = ["task", "start", "method"]
"""What a row of ``by_start`` rows with draws (``success_by_start``'s and a ``draw``
column) is grouped by."""


def uses_library(label: str) -> bool:
    """Whether a line (``method_label``) is of a skill-based method: its runs have a draw."""
    return split_method_label(label)[1] is not None


def _scores(group: pd.DataFrame) -> np.ndarray:
    return group.sort_values("seed")["success"].to_numpy(float)


def draw_table(rows: pd.DataFrame, profile_draw: int) -> pd.DataFrame:
    """Per task, start, skill-based line and draw: the seeds, each seed's success and their
    mean; ``profile`` marks the profile's own draw."""
    table = []
    drawn = rows[rows["draw"].notna()]
    for (task, start, method, draw), group in drawn.groupby([*KEYS, "draw"], sort=True):
        scores = _scores(group)
        table.append(
            {
                "task": task,
                "start": start,
                "method": method,
                "draw": int(draw),
                "profile": int(draw) == profile_draw,
                "seeds": len(scores),
                "each_seed": seed_values(scores, 3),
                "mean": float(scores.mean()),
            }
        )
    return pd.DataFrame(table)


def library_table(rows: pd.DataFrame, profile_draw: int) -> pd.DataFrame:
    """Per task, start and skill-based line: the draws and runs, the mean over every run,
    ``random_effects`` over the draws (the seed's and the library's standard deviations, the
    library's share of the variance, F's p), and the library's share over the draws other
    than the profile's (``unchosen_share``: NaN with fewer than two of them)."""
    table = []
    drawn = rows[rows["draw"].notna()]
    for (task, start, method), group in drawn.groupby(KEYS, sort=True):
        by_draw = {int(d): _scores(g) for d, g in group.groupby("draw", sort=True)}
        every = random_effects(list(by_draw.values()))
        unchosen = random_effects([s for d, s in by_draw.items() if d != profile_draw])
        table.append(
            {
                "task": task,
                "start": start,
                "method": method,
                "draws": ", ".join(str(d) for d in by_draw),
                "runs": int(every["runs"]),
                "mean": float(np.concatenate(list(by_draw.values())).mean()),
                "seed_sd": math.sqrt(every["ms_within"]),
                "library_sd": math.sqrt(every["between"]),
                "library_share": every["share"],
                "f": every["f"],
                "p": every["p"],
                "unchosen_share": unchosen["share"],
                "unchosen_p": unchosen["p"],
            }
        )
    return pd.DataFrame(table)


def draws_against_table(rows: pd.DataFrame, profile_draw: int) -> pd.DataFrame:
    """Per task, start, skill-based line and line without a library on the task: every
    draw's runs pooled against that line's seeds (``compare``: the difference of means,
    P(improvement), the one-sided permutation p of each side ahead), the verdict, and the
    draws whose mean lies below the midpoint of that line's mean and the profile's draw's."""
    table = []
    for (task, start), group in rows.groupby(["task", "start"], sort=True):
        drawn, undrawn = group[group["draw"].notna()], group[group["draw"].isna()]
        for method, ours in drawn.groupby("method", sort=True):
            own = ours[ours["draw"] == profile_draw]
            for baseline, theirs in undrawn.groupby("method", sort=True):
                x, y = ours["success"].to_numpy(float), _scores(theirs)
                compared = compare(x, y)
                midpoint = (y.mean() + own["success"].mean()) / 2 if len(own) else math.nan
                below = [
                    f"{int(d)} ({g['success'].mean():.3f})"
                    for d, g in ours.groupby("draw", sort=True)
                    if int(d) != profile_draw and g["success"].mean() < midpoint
                ]
                table.append(
                    {
                        "task": task,
                        "start": start,
                        "method": method,
                        "baseline": baseline,
                        "runs": len(x),
                        "baseline_seeds": len(y),
                        **compared,
                        "verdict": _verdict(compared, len(x), len(y)),
                        "midpoint": midpoint,
                        "below_midpoint": ", ".join(below) or "none",
                    }
                )
    return pd.DataFrame(table)


def _verdict(compared: dict[str, float], runs: int, seeds: int) -> str:
    if compared["p_ahead"] < SIGNIFICANCE:
        return "holds"
    if compared["p_behind"] < SIGNIFICANCE:
        return "does not hold"
    return f"not settled at {runs} runs against {seeds} seeds"


def markdown_draws(rows: pd.DataFrame, profile_draw: int) -> str:
    """The report's section on the library draws: the three tables above as markdown."""
    draws = draw_table(rows, profile_draw)
    heading = "## The skill library as a random factor\n\n"
    if draws.empty:
        return f"{heading}No skill-based line of the profile has a finished run in this home.\n"
    library = library_table(rows, profile_draw)
    against = draws_against_table(rows, profile_draw)
    lines = [
        heading.rstrip("\n"),
        "",
        "Each skill-based line's final policies on each draw of the skill library "
        f"(`skills.seed`; the profile's own is draw {profile_draw}), per start, each seed's "
        "success, their range and mean:",
        "",
        "| task | start | method | draw | seeds | each seed | mean |",
        "|---|---|---|---|---|---|---|",
    ]
    for _, row in draws.iterrows():
        draw = f"{row['draw']} (the profile's)" if row["profile"] else str(row["draw"])
        lines.append(
            f"| {_task(row)} | {row['start']} | {row['method']} | {draw} | {row['seeds']} | "
            f"{row['each_seed']} | {row['mean']:.3f} |"
        )
    lines += [
        "",
        "How much of the spread is the library's: the one-way random-effects analysis of "
        "variance over the draws (the seed's variance the mean square within draws, the "
        "library's max(0, (mean square between - within) / seeds per draw)); the library is a "
        f"significant factor where F's p is below {SIGNIFICANCE}. Beside it the library's "
        "share over the draws other than the profile's, which no result chose.",
        "",
        "| task | start | method | draws | runs | mean | seed's sd | library's sd | "
        "library's share | F's p | share, other draws | F's p, other draws |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, row in library.iterrows():
        lines.append(
            f"| {_task(row)} | {row['start']} | {row['method']} | {row['draws']} | "
            f"{row['runs']} | {row['mean']:.3f} | {_blank(row['seed_sd'], '.3f')} | "
            f"{_blank(row['library_sd'], '.3f')} | {_blank(row['library_share'], '.0%')} | "
            f"{_blank(row['p'], '.3g')} | {_blank(row['unchosen_share'], '.0%')} | "
            f"{_blank(row['unchosen_p'], '.3g')} |"
        )
    if not against.empty:
        lines += [
            "",
            "Every draw's runs pooled against each line without a library on the task: the "
            "difference of means and P(improvement) [95 % interval from 5 runs a side], the "
            "exact one-sided permutation p of the skill-based line ahead (it holds where p is "
            f"below {SIGNIFICANCE}), and each draw other than the profile's whose mean lies "
            "below the midpoint of the line's mean and the profile's draw's (a draw that fails "
            "where the profile's succeeds).",
            "",
            "| task | start | method | against | runs / seeds | difference | P(improvement) | "
            "p | verdict | draws below the midpoint |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for _, row in against.iterrows():
            difference = with_interval(
                row["difference"], row["difference_low"], row["difference_high"], 3, sign="+"
            )
            improvement = with_interval(
                row["p_improvement"], row["p_improvement_low"], row["p_improvement_high"]
            )
            lines.append(
                f"| {_task(row)} | {row['start']} | {row['method']} | {row['baseline']} | "
                f"{row['runs']} / {row['baseline_seeds']} | {difference} | {improvement} | "
                f"{row['p_ahead']:.3g} | {row['verdict']} | {row['below_midpoint']} "
                f"(midpoint {row['midpoint']:.3f}) |"
            )
    return "\n".join(lines) + "\n"


def _task(row: pd.Series) -> str:
    return str(row["task"]).removeprefix("workbench/")


def _blank(value: float, spec: str) -> str:
    """``value`` in ``spec``, or blank where it is NaN (too few draws or seeds)."""
    return "" if math.isnan(value) else f"{value:{spec}}"

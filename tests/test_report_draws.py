"""The skill library as a random factor: a skill-based line's runs over several draws of the
library, the share of the spread that is the library's, and the pooled runs against HER."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from tests.conftest import run_cli
from workbench.report.draws import (
    draw_table,
    draws_against_table,
    library_table,
    markdown_draws,
)
from workbench.report.statistics import random_effects

TABLE = "from the table"


def test_random_effects_splits_the_variance_between_the_draws_and_the_seeds():
    """Three draws of three seeds, means 2, 5 and 8, each seed 1 from its draw's mean: MS
    within 1, MS between 27, so F(2, 6) = 27 (p = 0.001) and the library's variance is
    (27 - 1) / 3; draws that differ by less than their seeds get none (share 0, p large)."""
    apart = random_effects([np.array([1.0, 2, 3]), np.array([4.0, 5, 6]), np.array([7.0, 8, 9])])
    assert apart["ms_within"] == pytest.approx(1.0)
    assert apart["ms_between"] == pytest.approx(27.0)
    assert apart["f"] == pytest.approx(27.0)
    assert apart["p"] == pytest.approx(0.001, rel=1e-3)
    assert apart["between"] == pytest.approx(26 / 3)
    assert apart["share"] == pytest.approx((26 / 3) / (26 / 3 + 1))
    close = random_effects([np.array([0.1, 0.9, 0.5]), np.array([0.2, 0.8, 0.45])])
    assert close["between"] == 0.0 and close["share"] == 0.0 and close["p"] > 0.5
    assert math.isnan(random_effects([np.array([0.3, 0.4])])["p"])  # one draw: no factor


def _rows(draws: dict[int, list[float]], her: list[float]) -> pd.DataFrame:
    """by-start rows of HERLASE on each draw and of HER (no library: draw NaN)."""
    rows = [
        {
            "task": "workbench/PickAndMove-v0",
            "start": TABLE,
            "method": "herlase-K1",
            "seed": seed,
            "success": value,
            "draw": float(draw),
        }
        for draw, values in draws.items()
        for seed, value in enumerate(values)
    ]
    rows += [
        {
            "task": "workbench/PickAndMove-v0",
            "start": TABLE,
            "method": "her",
            "seed": seed,
            "success": value,
            "draw": math.nan,
        }
        for seed, value in enumerate(her)
    ]
    return pd.DataFrame(rows)


def test_a_draw_below_the_midpoint_of_her_and_the_profiles_draw_is_named():
    """The profile's draw 1 at 0.6, HER at 0.0: draw 2 (0.5) lies above the midpoint 0.3 and
    draw 3 (0.05) below it; the 9 runs pooled against HER's 3 are one split of C(12, 3) = 220
    only if every run is above every HER seed (here draw 3's are not: p above 1/220)."""
    rows = _rows(
        {1: [0.55, 0.6, 0.65], 2: [0.45, 0.5, 0.55], 3: [0.0, 0.05, 0.1]}, [0.0, 0.0, 0.01]
    )
    draws = draw_table(rows, profile_draw=1).set_index("draw")
    assert draws.loc[1, "profile"] and not draws.loc[2, "profile"]
    assert draws["mean"].round(3).to_dict() == {1: 0.6, 2: 0.5, 3: 0.05}
    assert draws.loc[3, "each_seed"] == "0.000 / 0.050 / 0.100; range 0.000 to 0.100"
    (against,) = draws_against_table(rows, profile_draw=1).to_dict("records")
    assert (against["runs"], against["baseline_seeds"]) == (9, 3)
    assert against["midpoint"] == pytest.approx((0.6 + 0.01 / 3) / 2)
    assert against["below_midpoint"] == "3 (0.050)"
    assert 1 / 220 < against["p_ahead"] < 0.05 and against["verdict"] == "holds"
    (library,) = library_table(rows, profile_draw=1).to_dict("records")
    assert library["draws"] == "1, 2, 3" and library["runs"] == 9
    assert library["p"] < 0.05 and library["library_share"] > 0.9
    # over the two draws nobody chose (2 and 3), the library is as large a factor
    assert library["unchosen_share"] > 0.9


def test_draws_that_agree_leave_the_spread_to_the_seeds():
    """Draws whose seeds overlap: the library's share 0, F's p large; one draw alone is no
    factor (NaN shares, blank in the report); with no skill-based run the section says so."""
    rows = _rows({1: [0.2, 0.8, 0.5], 2: [0.3, 0.7, 0.55], 3: [0.25, 0.75, 0.5]}, [0.1, 0.2, 0.3])
    (library,) = library_table(rows, profile_draw=1).to_dict("records")
    assert library["library_share"] == 0.0 and library["p"] > 0.5
    one = library_table(_rows({1: [0.2, 0.8]}, [0.1]), profile_draw=1)
    assert math.isnan(one.loc[0, "library_share"]) and math.isnan(one.loc[0, "unchosen_share"])
    her_alone = _rows({}, [0.1, 0.2])
    assert "No skill-based line of the profile has a finished run" in markdown_draws(her_alone, 1)


@pytest.mark.slow
def test_report_sets_each_library_draws_runs_beside_the_profiles(home, tmp_path, capsys):
    """HERLASE trained on two draws of a tiny library (skills.seed 0, the profile's, and 1)
    and HER once, seed 0 each: `report --by-start N --draws 1` evaluates each draw's final
    policies and writes the draws' section, HER's run without a draw; the other draw's run is
    of the profile's cell but not left out. Without --draws it is left out, as a run of
    another config; --draws without --by-start, or not a list of seeds, is one line before
    any work."""
    profile = tmp_path / "draws.yaml"
    profile.write_text(
        "extends: smoke\nexperiment: draws\nmethods: [her, herlase]\ntiming: null\n"
        "report: false\nskills: {collect: {records: 16}}\n"
        "train: {epochs: 1, episodes_per_epoch: 2, cycles: 1, updates_per_cycle: 2, "
        "eval_episodes: 2}\n"
    )
    root = ["--home", str(home.root)]
    grid = [str(profile), "experiments={}"]  # smoke's skill-set experiment left out
    for draw in (0, 1):
        args = [*root, "run-pipeline", *grid, f"skills.seed={draw}", "--jobs", "2"]
        code, _, err = run_cli(args, capsys)
        assert code == 0, err
    code, out, err = run_cli([*root, "report", *grid, "--by-start", "2"], capsys)
    assert code == 0, err
    assert "**Left out**: 1 finished task run(s)" in out  # the other draw's HERLASE run
    code, out, err = run_cli([*root, "report", *grid, "--by-start", "2", "--draws", "1"], capsys)
    assert code == 0, err
    assert "## The skill library as a random factor" in out and "Left out" not in out
    assert "| PickAndMove-v0 | from the table | herlase-K1 | 0 (the profile's) | 1 |" in out
    assert "| PickAndMove-v0 | in hand | herlase-K1 | 1 | 1 |" in out
    rows = pd.read_csv(home.root / "reports" / "draws" / "draws.csv")
    herlase = rows[rows["method"] == "herlase-K1"]
    assert sorted(zip(herlase["draw"], herlase["start"], strict=True)) == [
        (0.0, "from the table"),
        (0.0, "in hand"),
        (1.0, "from the table"),
        (1.0, "in hand"),
    ]
    assert herlase["identity"].nunique() == 2  # each draw's run is a run of its own
    her = rows[rows["method"] == "her"]
    assert her["draw"].isna().all() and her["identity"].nunique() == 1
    for args, message in (
        (["--draws", "1"], "--draws compares final policies from their starts: give --by-start"),
        (["--by-start", "2", "--draws", "one"], "--draws 'one': give skills.seed values"),
    ):
        code, _, err = run_cli([*root, "report", *grid, *args], capsys)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err

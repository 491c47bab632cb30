"""Report: curves from MLflow (reused stages included), summaries with intervals, files."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_hex

from tests.conftest import run_cli
from workbench.config import load_config
from workbench.pipeline.by_start import PHASES, logged_row, metric_prefix
from workbench.pipeline.evaluate import wilson_interval
from workbench.pipeline.profile import PipelineConfig
from workbench.pipeline.report import task_stages
from workbench.report.comparison import (
    comparison_table,
    leader_table,
    markdown_comparison,
    markdown_ordering,
    ordering_table,
    skill_set_table,
)
from workbench.report.curves import per_seed_summary, success_curves, summary_table
from workbench.report.figures import draw_aggregates, draw_curves, line_look
from workbench.report.statistics import aggregates_with_intervals, compare, curve_band
from workbench.report.tables import results_table
from workbench.tracking import HASH_TAG, REUSED_FROM_TAG, STAGE_TAG, Tracker

CURVES = {
    ("her", 0): [0.0, 0.2, 0.6, 0.9],
    ("her", 1): [0.0, 0.0, 0.4, 0.5],
    ("herlase", 0): [0.5, 0.9, 1.0, 1.0],
}


def track_runs(home, profile: Path | None = None) -> Tracker:
    """``CURVES`` as runs of experiment ``exp``; with ``profile``, each of a cell of it under
    that cell's stage identity (as a worker of another home logs it to a shared store)."""
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    experiment = tracker.experiment("exp")
    identities = {}
    if profile is not None:
        stages = task_stages(load_config(PipelineConfig, str(profile), []))
        identities = {(t["method"], int(t["seed"])): i for i, t in stages.items()}
    for (method, seed), curve in CURVES.items():
        stage = f"train/workbench/PickAndMove-v0/{method}/seed{seed}"
        tags = {
            STAGE_TAG: stage,
            HASH_TAG: identities.get((method, seed), f"{method}{seed}"),
            "task": "workbench/PickAndMove-v0",
            "method": method,
            "seed": seed,
            **({"skill_set": "K1"} if method == "herlase" else {}),
        }
        run_id = tracker.start_run(experiment, stage, tags)
        for epoch, value in enumerate(curve, start=1):
            metrics = {"test/success_rate": value, "train/success_rate": value / 2}
            if method == "herlase":  # the executed calls' model error, as HERLASE logs it
                metrics["explore/model_error_object_m"] = 0.1 - 0.02 * (epoch - 1)
            # epoch N at step N; HER seed 1 as runs made before 2026-12-22 logged it, at N - 1
            tracker.log_metrics(run_id, metrics, step=epoch - int((method, seed) == ("her", 1)))
        tracker.finish(run_id)
        if method == "herlase":  # a later invocation that reused this stage
            reuse = tracker.start_run(experiment, stage, {**tags, REUSED_FROM_TAG: run_id})
            tracker.finish(reuse)
    return tracker


def test_curves_follow_reused_stages_and_count_each_identity_once(home):
    curves = success_curves(track_runs(home), "exp")
    assert sorted(curves["method"].unique()) == ["her", "herlase-K1"]
    herlase = curves[curves["method"] == "herlase-K1"]
    assert herlase["success"].tolist() == CURVES[("herlase", 0)]
    assert herlase["train_success"].tolist() == [v / 2 for v in CURVES[("herlase", 0)]]
    assert herlase["model_error_m"].tolist() == pytest.approx([0.1, 0.08, 0.06, 0.04])
    assert curves.loc[curves["method"] == "her", "model_error_m"].isna().all()
    assert len(curves) == sum(len(c) for c in CURVES.values())
    for _, run in curves.groupby("run_id"):  # the run logged from step 0 too
        assert run["epoch"].tolist() == [1, 2, 3, 4]


def test_summary_figures(home):
    """HER's two seeds: their means, each seed's value, and no interval (two seeds give at
    most three resampled means: no 95 % interval)."""
    summary = summary_table(success_curves(track_runs(home), "exp")).set_index("method")
    her = summary.loc["her"]
    assert her["seeds"] == 2
    assert her["final"] == pytest.approx(0.7)
    assert her["final_per_seed"] == "0.90 / 0.50; range 0.50 to 0.90"
    assert her["last3"] == pytest.approx((0.2 + 0.6 + 0.9 + 0.0 + 0.4 + 0.5) / 6)
    assert her["epochs_to_0.5"] == pytest.approx(3.5)  # epochs 3 and 4
    assert her["epochs_to_0.8_reached"] == 1 and her["epochs_to_0.8"] == pytest.approx(4)
    assert np.isnan(her["final_low"]) and np.isnan(her["final_iqm_high"])
    assert summary.loc["herlase-K1", "epochs_to_0.5"] == 1


def test_intervals_start_at_five_seeds_and_bracket_the_mean_and_the_iqm():
    values = np.array([0.1, 0.2, 0.9, 0.4, 0.5, np.nan])
    estimates = aggregates_with_intervals(values)
    assert estimates["mean"] == pytest.approx(0.42)
    assert estimates["iqm"] == pytest.approx((0.2 + 0.4 + 0.5) / 3)  # one cut from each end
    for name in ("mean", "iqm"):
        assert estimates[f"{name}_low"] < estimates[name] < estimates[f"{name}_high"]
    four = aggregates_with_intervals(np.array([0.1, 0.2, 0.9, 0.4]))
    assert four["mean"] == pytest.approx(0.4) and np.isnan(four["mean_low"]), "4 seeds: none"
    assert all(np.isnan(v) for v in aggregates_with_intervals(np.array([np.nan])).values())


def test_results_table_gives_each_start_its_iqm_interval_from_five_seeds():
    """The zoo-style table: a line with 5 seeds gets an interval around its IQM from each
    start, with the count; one with 2 the mean, each seed's value and their range, called a
    range; the curve's figures come from the summary."""
    seeds = {"herlase-K1": 5, "her": 2}
    curves = pd.DataFrame(
        {"task": "workbench/PickAndMove-v0", "method": method, "seed": seed, "epoch": epoch}
        | {"run_id": f"{method}{seed}", "success": min(1.0, 0.3 * epoch)}
        for method, n in seeds.items()
        for seed in range(n)
        for epoch in (1, 2, 3)
    )
    by_start = pd.DataFrame(
        {"task": "workbench/PickAndMove-v0", "method": method, "seed": seed, "start": start}
        | {"success": (0.9 if method == "her" else 0.5) - 0.1 * seed - shift}
        for method, n in seeds.items()
        for seed in range(n)
        for start, shift in (("from the table", 0.2), ("in hand", 0.0))
    )
    take = {"task": "workbench/TakeAOutOfB-v0", "method": "her", "start": "its own starts"}
    curves = pd.concat([curves, curves[curves["method"] == "her"].assign(task=take["task"])])
    by_start = pd.concat(
        [by_start, pd.DataFrame([take | {"seed": s, "success": 0.4} for s in (0, 1)])]
    )
    table = results_table(summary_table(curves), by_start)
    on_take = table[table["task"] == "TakeAOutOfB-v0"].iloc[0]
    assert on_take["its own starts"] == "mean 0.40 (0.400 / 0.400; range 0.400 to 0.400)"
    assert on_take["from the table"] == on_take["in hand"] == "", "no such start"
    table = table[table["task"] == "PickAndMove-v0"].set_index("method")
    assert table.loc["her", "its own starts"] == ""
    assert list(table.columns) == [
        "task",
        "seeds",
        "from the table",
        "in hand",
        "its own starts",
        "area under curve",
        "epochs to 0.5",
    ]
    cell = table.loc["herlase-K1", "from the table"]  # seeds' 0.3 / 0.2 / 0.1 / 0.0 / -0.1
    assert cell.startswith("IQM 0.10 [") and cell.endswith("], n = 5")
    low, high = cell.split(" [")[1].split("]")[0].split(", ")
    assert float(low) < 0.1 < float(high)
    assert table.loc["her", "in hand"] == "mean 0.85 (0.900 / 0.800; range 0.800 to 0.900)"
    assert table.loc["her", "epochs to 0.5"] == "2.0 (2.00 / 2.00; range 2.00 to 2.00) (2/2)"


def test_results_table_scores_the_paper_s_test_and_leaves_a_policy_without_it_blank():
    """Under the paper's test (``solved_once``, an episode solved at any step) the same table
    is drawn from that column; a policy whose phases the evaluation could not tell (a PAS
    policy's: None) is not scored there, the others are."""
    curves = pd.DataFrame(
        {"task": "workbench/PickAndMove-v0", "method": method, "seed": seed, "epoch": 1}
        | {"run_id": f"{method}{seed}", "success": 0.1}
        for method in ("herlase-K1", "pas")
        for seed in range(2)
    )
    by_start = pd.DataFrame(
        {"task": "workbench/PickAndMove-v0", "method": method, "seed": seed}
        | {"start": "from the table", "success": 0.3 + 0.1 * seed}
        | {"solved_once": 0.5 + 0.1 * seed if method == "herlase-K1" else None}
        for method in ("herlase-K1", "pas")
        for seed in range(2)
    )
    table = results_table(summary_table(curves), by_start, "solved_once").set_index("method")
    assert list(table.columns) == ["task", "seeds", "from the table"], "no curve"
    assert table.loc["herlase-K1", "from the table"] == (
        "mean 0.55 (0.500 / 0.600; range 0.500 to 0.600)"
    )
    assert table.loc["pas", "from the table"] == "not evaluated"
    last_step = results_table(summary_table(curves), by_start).set_index("method")
    assert (
        last_step.loc["pas", "from the table"] == "mean 0.35 (0.300 / 0.400; range 0.300 to 0.400)"
    )


def test_a_result_logged_before_a_phase_was_kept_is_evaluated_again():
    prefix = metric_prefix(200, 0, "from the table")
    before = {prefix + field: 0.5 for field in ("success", "episodes", "reached", "held")}
    assert logged_row(before, prefix) is None
    whole = before | {prefix + phase: 0.5 for phase in PHASES}
    assert logged_row(whole, prefix)["solved_once"] == 0.5
    no_phases = {prefix + "success": 0.2, prefix + "episodes": 200}  # a PAS policy's, before
    assert logged_row(no_phases, prefix) is None


def test_intervals_repeat_whatever_numpys_global_generator_holds():
    """The same seeds give the same intervals in any report, whatever else drew from numpy's
    global generator before (rliable's bootstrap draws from it), and leave it as it was."""
    values, other = np.array([0.1, 0.3, 0.2, 0.6, 0.5]), np.array([0.0, 0.2, 0.1, 0.3, 0.4])
    curves = np.array([[0.1, 0.4], [0.2, 0.5], [0.0, 0.7], [0.3, 0.2], [0.4, 0.1]])
    results = []
    for global_seed in (1, 2):
        np.random.seed(global_seed)
        results.append(
            (aggregates_with_intervals(values), compare(values, other), curve_band(curves))
        )
        assert np.random.random() == np.random.RandomState(global_seed).random()  # left as it was
    (first, first_compared, first_band), (second, second_compared, second_band) = results
    assert first == second and first_compared == second_compared
    for a, b in zip(first_band, second_band, strict=True):
        np.testing.assert_array_equal(a, b)


def test_each_method_is_compared_with_her_on_its_task(home):
    """HERLASE's one seed against HER's two: the differences of final success, the last 3
    epochs and area under the curve, no interval (too few seeds), and a probability of
    improvement of 1 (it beats both)."""
    table = comparison_table(per_seed_summary(success_curves(track_runs(home), "exp")))
    assert len(table) == 1
    row = table.iloc[0]
    assert (row["method"], row["baseline"], row["seeds"], row["baseline_seeds"]) == (
        "herlase-K1",
        "her",
        1,
        2,
    )
    assert row["final_difference"] == pytest.approx(1.0 - 0.7)
    assert row["auc_difference"] == pytest.approx(0.85 - (0.425 + 0.225) / 2)
    for column in ("final", "last3", "auc"):
        assert np.isnan(row[f"{column}_difference_low"]) and np.isnan(
            row[f"{column}_difference_high"]
        )
        assert row[f"{column}_p_improvement"] == 1.0


def test_herlase_is_put_against_every_other_line_the_other_way_round():
    """The paper's ordering: HERLASE against each other method of its task, PAS among them;
    HERLASE's skill sets are not compared with each other."""
    runs = pd.DataFrame(
        [
            ("t", method, seed, value)
            for method, values in {
                "herlase-K1": [0.9, 0.8, 1.0],
                "herlase-K2": [0.5, 0.6, 0.4],
                "her": [0.1, 0.9, 0.0],
                "pas": [0.3, 0.2, 0.4],
            }.items()
            for seed, value in enumerate(values)
        ],
        columns=["task", "method", "seed", "final"],
    )
    table = leader_table(runs, ["final"]).set_index(["method", "baseline"])
    assert sorted(table.index) == [
        ("herlase-K1", "her"),
        ("herlase-K1", "pas"),
        ("herlase-K2", "her"),
        ("herlase-K2", "pas"),
    ]
    assert table.loc[("herlase-K1", "pas"), "final_p_improvement"] == 1.0
    assert np.isnan(table.loc[("herlase-K1", "pas"), "final_p_improvement_low"]), "3 a side"
    assert table.loc[("herlase-K1", "pas"), "final_p_ahead"] == pytest.approx(1 / 20)
    assert table.loc[("herlase-K2", "her"), "final_p_improvement"] == pytest.approx(6 / 9)
    assert leader_table(runs[runs["method"] == "her"], ["final"]).empty


def test_each_skill_set_is_put_against_the_same_line_with_k1():
    """The paper's Experiment 2: HERLASE's K2 and K3 lines, and a variant's K2 line, each
    against the same line with K1 on their task; HER (no skill set) and a line whose K1 did
    not run on that task are not compared."""
    values = {
        ("t", "herlase-K1"): [0.9, 0.8, 1.0],
        ("t", "herlase-K2"): [0.5, 0.6, 0.4],
        ("t", "herlase-K3"): [0.9, 0.8, 1.0],
        ("t", "herlase-grip-policy-K1"): [0.2, 0.3, 0.1],
        ("t", "herlase-grip-policy-K2"): [0.6, 0.7, 0.8],
        ("t", "her"): [0.1, 0.9, 0.0],
        ("u", "herlase-K2"): [0.5, 0.6, 0.4],
    }
    runs = pd.DataFrame(
        [
            (task, method, seed, value)
            for (task, method), seeds in values.items()
            for seed, value in enumerate(seeds)
        ],
        columns=["task", "method", "seed", "final"],
    )
    table = skill_set_table(runs, ["final"]).set_index(["task", "method", "baseline"])
    assert sorted(table.index) == [
        ("t", "herlase-K2", "herlase-K1"),
        ("t", "herlase-K3", "herlase-K1"),
        ("t", "herlase-grip-policy-K2", "herlase-grip-policy-K1"),
    ]
    assert table.loc[("t", "herlase-K2", "herlase-K1"), "final_p_improvement"] == 0.0
    assert table.loc[("t", "herlase-K3", "herlase-K1"), "final_p_improvement"] == 0.5
    assert table.loc[("t", "herlase-K2", "herlase-K1"), "final_difference"] == pytest.approx(-0.4)
    assert table.loc[("t", "herlase-grip-policy-K2", "herlase-grip-policy-K1"), "seeds"] == 3
    assert skill_set_table(runs[runs["method"] != "herlase-K1"], ["final"]).set_index(
        "method"
    ).index.tolist() == ["herlase-grip-policy-K2"]


def test_the_ordering_is_judged_per_task_by_permutation_p_and_names_who_is_ahead():
    """Task "lead": HERLASE above both lines in final success (from the table) and area, 5
    seeds a side (one-sided p 1/252): holds. Task "behind": HER with the policy's grip ahead
    from the table, 5 seeds a side (the logged last epoch says otherwise, and the table start
    stands for final success): does not hold, and says by how much. Task "three": every
    HERLASE seed above every HER seed, 3 a side: p = 1/20 = 0.05, not settled. Task "alone":
    HERLASE alone, not judged. Task "unrun": HERLASE ahead of HER, but the grid plans HER +
    ParamNoise there too, and HERLASE with the policy's grip, neither run: not judged."""
    curves, table = [], []
    ran = {
        "lead": {"herlase-K1": (0.9, 0.6), "her": (0.1, 0.1), "pas": (0.2, 0.1)},
        "behind": {"herlase-K1": (0.9, 0.6), "her-grip-policy": (0.5, 0.2)},
        "three": {"herlase-K1": (0.9, 0.6), "her": (0.1, 0.1)},
        "alone": {"herlase-K1": (0.9, 0.6)},
        "unrun": {"herlase-K1": (0.9, 0.6), "her": (0.1, 0.1)},
    }
    for task, lines in ran.items():
        for method, (final, auc) in lines.items():
            for seed in range(3 if task == "three" else 5):
                curves.append((task, method, seed, final + 0.01 * seed, auc + 0.01 * seed))
                from_table = 0.3 if task == "behind" and method == "herlase-K1" else final
                table.append((task, method, seed, from_table + 0.01 * seed))
    curves = pd.DataFrame(curves, columns=["task", "method", "seed", "final", "auc"])
    table = pd.DataFrame(table, columns=["task", "method", "seed", "from the table"])
    planned = {task: set(lines) for task, lines in ran.items()}
    planned["unrun"] |= {"her_paramnoise", "herlase-grip-policy-K1"}
    ordering = ordering_table(
        leader_table(curves, ["final", "auc"]), leader_table(table, ["from the table"]), planned
    ).set_index(["task", "method"])
    assert ordering["verdict"].to_dict() == {
        ("alone", "herlase-K1"): "not judged",
        ("behind", "herlase-K1"): "does not hold",
        ("lead", "herlase-K1"): "holds",
        ("three", "herlase-K1"): "not settled at 3 seeds",
        ("unrun", "herlase-K1"): "not judged",
        ("unrun", "herlase-grip-policy-K1"): "not judged",
    }
    lead, behind = ordering.loc[("lead", "herlase-K1")], ordering.loc[("behind", "herlase-K1")]
    assert lead["lines"] == 2 and lead["where not"] == ""
    assert behind["where not"].startswith(
        "her-grip-policy ahead in final success from the table by 0.20 [0.18, 0.22], "
        "P(improvement) 0.00 [0.00, 0.00], p = 0.00397 (5 / 5 seeds)"
    ), "the area (HERLASE ahead, 5 seeds a side) holds"
    assert ordering.loc[("three", "herlase-K1"), "where not"] == (
        "ahead in every pair of seeds in 2 comparison(s), where p is the least the seeds allow"
    )
    assert ordering.loc[("unrun", "herlase-K1"), "where not"] == "her_paramnoise (no run)"
    assert ordering.loc[("alone", "herlase-K1"), "where not"] == (
        "it did not run beside another line"
    )
    assert ordering.loc[("unrun", "herlase-grip-policy-K1"), "lines"] == 0
    assert "| behind | herlase-K1 | 1 | does not hold | her-grip-policy ahead" in (
        markdown_ordering(ordering.reset_index())
    )


def test_a_start_one_task_has_not_is_left_blank_in_its_comparison():
    """By start, Pick and Move has table starts and Take A out of B its own: each task is
    compared on the starts it has, the other cells of its row blank."""
    runs = pd.DataFrame(
        [
            (
                task,
                method,
                seed,
                value if task == "pnm" else np.nan,
                np.nan if task == "pnm" else value,
            )
            for task in ("pnm", "take")
            for method, value in {"herlase-K1": 0.8, "her": 0.1}.items()
            for seed in range(3)
        ],
        columns=["task", "method", "seed", "from the table", "its own starts"],
    )
    table = leader_table(runs, ["from the table", "its own starts"]).set_index("task")
    assert table.loc["pnm", "from the table_p_improvement"] == 1.0
    assert np.isnan(table.loc["pnm", "its own starts_p_improvement"])
    assert table.loc["take", "its own starts_difference"] == pytest.approx(0.7)
    lines = markdown_comparison(table.reset_index()).splitlines()
    assert lines[2].startswith("| pnm | herlase-K1 | her | 3 / 3 | +0.70 | 1.00 | 0.05 |")
    assert lines[2].endswith("|  |  |  |") and lines[3].startswith(
        "| take | herlase-K1 | her | 3 / 3 |  |  |  | +0.70"
    )


def test_probability_of_improvement_counts_ties_half_and_its_interval_spans_noise():
    assert compare(np.array([1.0, 2.0]), np.array([0.0, 2.0]))["p_improvement"] == 0.625
    assert compare(np.array([0.3]), np.array([0.3]))["p_improvement"] == 0.5
    noisy = compare(np.array([0.2, 0.9, 0.5, 0.4, 0.3]), np.array([0.6, 0.1, 0.7, 0.5, 0.2]))
    assert noisy["difference_low"] < 0.0 < noisy["difference_high"]  # no difference resolved
    assert noisy["p_improvement_low"] < 0.5 < noisy["p_improvement_high"]
    assert noisy["p_ahead"] > 0.05 and noisy["p_behind"] > 0.05
    apart = compare(np.array([0.8, 0.9, 1.0, 0.85, 0.95]), np.array([0.0, 0.1, 0.2, 0.05, 0.15]))
    assert apart["p_improvement"] == 1.0 and apart["p_improvement_low"] == 1.0
    assert 0.6 < apart["difference_low"] <= 0.8 <= apart["difference_high"] < 1.0
    assert apart["p_ahead"] == pytest.approx(1 / 252) and apart["p_behind"] == 1.0
    three = compare(np.array([0.8, 0.9, 1.0]), np.array([0.0, 0.1, 0.2]))
    assert np.isnan(three["p_improvement_low"]) and three["p_ahead"] == pytest.approx(0.05)


def test_the_wilson_interval_covers_its_rate_and_stays_inside_zero_and_one():
    low, high = wilson_interval(20, 40)
    assert low < 0.5 < high and high - low == pytest.approx(0.30, abs=0.01)
    assert wilson_interval(0, 40)[0] == 0.0 and 0.0 < wilson_interval(0, 40)[1] < 0.1
    assert 0.9 < wilson_interval(40, 40)[0] < 1.0 == wilson_interval(40, 40)[1]


def test_report_command_writes_figure_table_and_curves(home, tmp_path, capsys):
    profile = tmp_path / "p.yaml"
    profile.write_text(
        "experiment: exp\ntasks: [workbench/PickAndMove-v0]\nmethods: [her, herlase]\n"
        "seeds: [0, 1]\nexperiments:\n"
        "  lookahead_only: {tasks: [workbench/PickAndMove-v0], methods: [herlase]}\n"
    )
    track_runs(home, profile)
    code, out, err = run_cli(["--home", str(home.root), "report", str(profile)], capsys)
    assert code == 0, err
    assert "herlase-K1" in out
    folder = home.root / "reports" / "exp"
    for name in ("success.png", "success.svg", "lookahead_only.png", "summary.csv", "report.md"):
        assert (folder / name).stat().st_size > 0
    assert (folder / "success.pdf").read_bytes().startswith(b"%PDF")
    assert ">HERLASE</text>" in (folder / "success.svg").read_text(), "text as text"
    # HERLASE's model error, a figure per grid holding a HERLASE run
    for name in ("success_model_error.png", "lookahead_only_model_error.svg"):
        assert (folder / name).stat().st_size > 0
    curves = pd.read_csv(folder / "curves.csv")
    assert curves.groupby("figure").size().to_dict() == {"main": 12, "lookahead_only": 4}
    report = (folder / "report.md").read_text()
    assert "| PickAndMove-v0 | herlase-K1 | 1 |" in report
    assert "| PickAndMove-v0 | her | 2 |" in report
    assert "## Experiment `lookahead_only`" in report
    assert "![main: model error](success_model_error.png)" in report
    assert "| PickAndMove-v0 | herlase-K1 | her | 1 / 2 | +0.30 | 1.00 |" in report  # 1 seed
    assert report.strip() in out, "piped, the report is its Markdown, no row wrapped"
    assert "HERLASE against each other line on the same task" in report
    assert "| PickAndMove-v0 | herlase-K1 | her | 1 / 2 |" in report
    assert report.index("## The paper's ordering, task by task") < report.index("## Test success")
    assert (
        "| PickAndMove-v0 | herlase-K1 | 1 | not settled at 1 seed | ahead in every pair of "
        "seeds in 2 comparison(s), where p is the least the seeds allow |"
    ) in report
    assert (
        "**Too few seeds for a verdict:** the smallest one-sided p these seeds allow is 0.333"
        in (report)
    ), "1 seed against 2: p is at least 1/3"
    compared = pd.read_csv(folder / "comparison.csv")  # lookahead_only ran no other line
    assert compared[["figure", "table"]].values.tolist() == [
        ["main", "against_her"],
        ["main", "herlase_against"],
    ]
    # a report of HERLASE alone, in the same folder: nothing of the earlier one stays, and
    # nothing else goes
    (folder / "notes.md").write_text("mine")
    overrides = ["methods=[herlase]", "experiments={}"]
    code, _, err = run_cli(["--home", str(home.root), "report", str(profile), *overrides], capsys)
    assert code == 0, err
    assert not (folder / "comparison.csv").exists(), "no other line: no comparison"
    assert not (folder / "lookahead_only.png").exists()
    assert set(pd.read_csv(folder / "curves.csv")["method"]) == {"herlase-K1"}
    assert pd.read_csv(folder / "ordering.csv")["where not"].tolist() == [
        "it did not run beside another line"
    ]
    assert (folder / "notes.md").read_text() == "mine"
    # a line the profile plans and nothing ran leaves the ordering not judged, and is named
    overrides = ["methods=[her, herlase, pas]", "experiments={}"]
    code, _, err = run_cli(["--home", str(home.root), "report", str(profile), *overrides], capsys)
    assert code == 0, err
    assert pd.read_csv(folder / "ordering.csv")["where not"].tolist() == ["pas-K1 (no run)"]


def test_report_keeps_to_the_profiles_grids(home, tmp_path, capsys):
    """Runs of the experiment outside the profile's tasks, methods and seeds are left out."""
    profile = tmp_path / "p.yaml"
    profile.write_text("experiment: exp\ntasks: [workbench/PickAndMove-v0]\nseeds: [1]\n")
    track_runs(home, profile)
    code, _, err = run_cli(["--home", str(home.root), "report", str(profile)], capsys)
    assert code == 0, err
    curves = pd.read_csv(home.root / "reports" / "exp" / "curves.csv")
    assert set(zip(curves["method"], curves["seed"], strict=True)) == {("her", 1)}
    assert not (home.root / "reports" / "exp" / "left-out.csv").exists(), "none of its cells"
    assert not (home.root / "reports" / "exp" / "success_model_error.png").exists(), "no HERLASE"


def test_report_on_an_empty_experiment_is_an_input_error(home, tmp_path, capsys):
    profile = tmp_path / "p.yaml"
    profile.write_text("experiment: nothing\ntasks: [workbench/PickAndMove-v0]\n")
    code, _, err = run_cli(["--home", str(home.root), "report", str(profile)], capsys)
    assert code == 2 and "experiment 'nothing' holds no finished task runs" in err


def _grid_curves(grid: dict[str, dict[str, int]]) -> pd.DataFrame:
    rows = [
        {"task": f"workbench/{task}", "method": method, "seed": seed, "epoch": epoch}
        | {"run_id": f"{task}{method}{seed}", "success": 0.1 * epoch}
        for task, methods in grid.items()
        for method, seeds in methods.items()
        for seed in range(seeds)
        for epoch in (1, 2, 3)
    ]
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    ("grid", "titles", "names"),
    [
        (
            {"PutAInsideB-v0": {"her": 4, "herlase-K1": 2}, "PickAndMove-v0": {"her": 2}},
            {"PickAndMove-v0\nn = 2", "PutAInsideB-v0\nn: HER 4, HERLASE 2"},
            ["HER", "HERLASE"],
        ),
        (
            {"PickAndMove-v0": {m: 1 for m in ("her_pas-K1", "pas-K1", "her_paramnoise", "her")}},
            {"PickAndMove-v0\nn = 1"},
            ["HER", "HER + ParamNoise", "PAS", "HER-PAS"],
        ),
    ],
    ids=["two panels, seeds differing", "one panel, smoke's four labels"],
)
def test_a_figure_has_one_legend_inside_it_and_each_panel_gives_its_own_seeds(grid, titles, names):
    """A method with 4 seeds on one task and 2 on another reads 4 and 2 in their panels' titles
    (not '2-4'); the figure's one legend names each line once, in the registry's order, and is
    not clipped (smoke's once read 'ER')."""
    figure = draw_curves(_grid_curves(grid))
    figure.canvas.draw()
    assert all(axis.get_legend() is None for axis in figure.axes)
    (legend,) = figure.legends
    box = legend.get_window_extent()
    assert figure.bbox.x0 <= box.x0 and box.x1 <= figure.bbox.x1, box
    assert figure.bbox.y0 <= box.y0 and box.y1 <= figure.bbox.y1, box
    assert [t.get_text() for t in legend.get_texts()] == names
    assert {axis.get_title() for axis in figure.axes if axis.get_title()} == titles
    plt.close(figure)


def test_a_line_keeps_its_colour_dashes_and_name_in_every_figure():
    """The paper's names, and one look per line whatever else a figure holds: HERLASE is the
    same purple beside HER alone, beside its own skill sets and beside every other line."""
    figures = [
        {"PickAndMove-v0": {"her": 1, "herlase-K1": 1}},
        {"PickAndMove-v0": {"her": 1, "herlase-K1": 1, "herlase-K2": 1, "herlase-K3": 1}},
        {"PickAndMove-v0": {m: 1 for m in ("her", "her-grip-policy", "her_paramnoise", "pas-K1",
                                            "her_pas-K1", "herlase-K1", "herlase-grip-policy-K1")}},
    ]  # fmt: skip
    seen: dict[str, set[tuple[str, str]]] = {}
    for grid in figures:
        figure = draw_curves(_grid_curves(grid))
        (legend,) = figure.legends
        for handle, text in zip(legend.legend_handles, legend.get_texts(), strict=True):
            look = (to_hex(handle.get_color()), str(handle.get_linestyle()))
            seen.setdefault(text.get_text(), set()).add(look)
        plt.close(figure)
    assert all(len(looks) == 1 for looks in seen.values()), seen
    assert set(seen) == {
        "HER", "HER (policy's grip)", "HER + ParamNoise", "PAS", "HER-PAS", "HERLASE",
        "HERLASE (policy's grip)", "HERLASE (K2)", "HERLASE (K3)",
    }  # fmt: skip
    assert len({look for looks in seen.values() for look in looks}) == len(seen)


@pytest.mark.slow
def test_report_by_start_evaluates_each_final_policy_from_the_table_and_in_hand(
    home, tmp_path, capsys, monkeypatch
):
    """A profile's finished runs, each evaluated from each start: every in-hand episode holds
    the object from its first step, no table start of a one-epoch policy does, and Take A out
    of B (no in-hand start) is evaluated from its own; the rows reach by-start.csv and the
    report's table, one per (task, method), seeds in order. The next report reads the results
    back from the runs instead of evaluating again; under a changed profile the runs of the
    earlier one are left out of the report and listed."""
    profile = tmp_path / "p.yaml"
    profile.write_text(
        "experiment: starts\ntasks: [workbench/PickAndMove-v0, workbench/TakeAOutOfB-v0]\n"
        "seeds: [0, 1]\nreport: false\n"
        "train: {epochs: 1, episodes_per_epoch: 2, cycles: 1, updates_per_cycle: 2, "
        "eval_episodes: 2}\n"
    )
    code, _, err = run_cli(["--home", str(home.root), "run-pipeline", str(profile)], capsys)
    assert code == 0, err
    code, out, err = run_cli(
        ["--home", str(home.root), "report", str(profile), "--by-start", "3"], capsys
    )
    assert code == 0, err
    rows = pd.read_csv(home.root / "reports" / "starts" / "by-start.csv")
    take = rows[rows["task"] == "workbench/TakeAOutOfB-v0"]
    assert sorted(zip(take["seed"], take["start"], strict=True)) == [
        (0, "its own starts"),
        (1, "its own starts"),
    ]
    rows = rows[rows["task"] == "workbench/PickAndMove-v0"]
    assert sorted(zip(rows["seed"], rows["start"], strict=True)) == [
        (0, "from the table"),
        (0, "in hand"),
        (1, "from the table"),
        (1, "in hand"),
    ]
    assert (rows["episodes"] == 3).all() and rows["identity"].nunique() == 2
    in_hand, table = rows[rows["start"] == "in hand"], rows[rows["start"] == "from the table"]
    assert (in_hand["held"] == 1.0).all() and (table["held"] < 1.0).all()
    assert (rows["success_low"] <= rows["success"]).all()
    assert (rows["success"] <= rows["success_high"]).all()
    assert "## Test success by start" in out
    assert "| PickAndMove-v0 | her | 2 |" in out

    def evaluated_again(*args, **kwargs):
        raise AssertionError("a logged result was evaluated again")

    monkeypatch.setattr("workbench.pipeline.by_start.evaluate_policy", evaluated_again)
    code, _, err = run_cli(
        ["--home", str(home.root), "report", str(profile), "--by-start", "3"], capsys
    )
    assert code == 0, err
    again = pd.read_csv(home.root / "reports" / "starts" / "by-start.csv")
    pd.testing.assert_frame_equal(again[again["task"] == "workbench/PickAndMove-v0"], rows)
    # the profile changed under its experiment's name and one cell ran again: the report
    # draws that run alone and lists the 4 of the earlier config, its cell's among them
    profile.write_text(profile.read_text().replace("eval_episodes: 2", "eval_episodes: 3"))
    grid = [str(profile), "seeds=[0]", "tasks=[workbench/PickAndMove-v0]"]
    code, _, err = run_cli(["--home", str(home.root), "run-pipeline", *grid], capsys)
    assert code == 0, err
    code, out, err = run_cli(["--home", str(home.root), "report", str(profile)], capsys)
    assert code == 0, err
    curves = pd.read_csv(home.root / "reports" / "starts" / "curves.csv")
    assert curves.groupby(["task", "seed"])["run_id"].nunique().to_dict() == {
        ("workbench/PickAndMove-v0", 0): 1
    }
    left_out = pd.read_csv(home.root / "reports" / "starts" / "left-out.csv")
    assert sorted(zip(left_out["task"], left_out["seed"], strict=True)) == [
        ("workbench/PickAndMove-v0", 0),
        ("workbench/PickAndMove-v0", 1),
        ("workbench/TakeAOutOfB-v0", 0),
        ("workbench/TakeAOutOfB-v0", 1),
    ]
    assert not set(left_out["run_id"]) & set(curves["run_id"])
    assert "**Left out**: 4 finished task run(s)" in out
    assert "PickAndMove-v0 her seeds 0, 1; TakeAOutOfB-v0 her seeds 0, 1." in out


@pytest.mark.slow
def test_runs_exported_from_one_home_are_reported_from_another(home, tmp_path, capsys, monkeypatch):
    """Two seeds run in two homes, each exported, both imported into a third in one call (a
    call with a skill bundle among them imports none): its report
    holds both seeds' curves as the homes logged them, by-start evaluates both policies, a
    second import changes nothing, the runs exported again from there carry their by-start
    results to a fourth home, and a bundle of another kind is refused whole."""
    import json

    from workbench.home import Home
    from workbench.pipeline.run_bundle import RUN_RECORD

    profile = tmp_path / "p.yaml"
    profile.write_text(
        "experiment: moved\ntasks: [workbench/PickAndMove-v0]\nseeds: [0, 1]\nreport: false\n"
        "train: {epochs: 3, episodes_per_epoch: 2, cycles: 1, updates_per_cycle: 2, "
        "eval_episodes: 2}\n"
    )
    bundles = []
    for seed in (0, 1):
        source = tmp_path / f"run{seed}"
        args = ["--home", str(source), "run-pipeline", str(profile), f"seeds=[{seed}]"]
        assert run_cli(args, capsys)[0] == 0
        bundle = tmp_path / f"seed{seed}.tar.gz"
        args = ["--home", str(source), "runs", "export", str(profile), str(bundle)]
        args += ["--rollout-epochs", "2"]
        code, out, err = run_cli(args, capsys)
        assert code == 0 and "1 task run(s)" in out, err
        bundles.append(bundle)
    # a skill bundle among them: refused before any is imported
    args = ["--home", str(home.root), "runs", "import", *map(str, bundles)]
    code, _, err = run_cli([*args, "pipelines/skills/paper.tar.gz"], capsys)
    assert code == 2 and "is not one of task runs" in err, err
    assert not home.stages.is_dir() or not any(home.stages.iterdir())
    code, out, err = run_cli(args, capsys)
    assert code == 0 and out.count("imported") == 2, err
    code, out, _ = run_cli(["--home", str(home.root), "runs", "import", str(bundles[0])], capsys)
    assert code == 0 and "already present" in out
    finished = [p for p in home.stages.iterdir() if (p / RUN_RECORD).is_file()]
    assert len(finished) == 2
    for folder in finished:
        rollouts = sorted(p.name for p in (folder / "rollouts").iterdir())
        assert rollouts == [f"epoch000{e}_{v}.npz" for e in (1, 3) for v in ("test", "train")]
    code, out, err = run_cli(
        ["--home", str(home.root), "report", str(profile), "--by-start", "2"], capsys
    )
    assert code == 0, err
    curves = pd.read_csv(home.root / "reports" / "moved" / "curves.csv")
    assert sorted(curves["seed"].unique()) == [0, 1] and set(curves["epoch"]) == {1, 2, 3}

    def seed_of(folder):  # the manifest holds the values away from defaults: seed 0 is absent
        return json.loads((folder / "manifest.json").read_text())["config"].get("seed", 0)

    for seed, folder in enumerate(sorted(finished, key=seed_of)):
        logged = json.loads((folder / RUN_RECORD).read_text())["metrics"]["test/success_rate"]
        mine = curves[curves["seed"] == seed].sort_values("epoch")["success"].tolist()
        assert mine == [value for _, value in logged]
    by_start = pd.read_csv(home.root / "reports" / "moved" / "by-start.csv")
    assert sorted(by_start["seed"].unique()) == [0, 1]
    # exported again from the home that imported and evaluated them, the runs carry those
    # results to the next home, whose report evaluates nothing
    carried = tmp_path / "both.tar.gz"
    args = ["--home", str(home.root), "runs", "export", str(profile), str(carried)]
    code, out, err = run_cli(args, capsys)
    assert code == 0 and "2 task run(s)" in out, err
    third = tmp_path / "third"
    assert run_cli(["--home", str(third), "runs", "import", str(carried)], capsys)[0] == 0

    def evaluated_again(*args, **kwargs):
        raise AssertionError("a carried result was evaluated again")

    monkeypatch.setattr("workbench.pipeline.by_start.evaluate_policy", evaluated_again)
    code, _, err = run_cli(
        ["--home", str(third), "report", str(profile), "--by-start", "2"], capsys
    )
    assert code == 0, err
    carried_rows = pd.read_csv(third / "reports" / "moved" / "by-start.csv")
    columns = ["seed", "start", "success", "episodes", "held"]
    key = ["seed", "start"]
    pd.testing.assert_frame_equal(
        carried_rows[columns].sort_values(key).reset_index(drop=True),
        by_start[columns].sort_values(key).reset_index(drop=True),
    )
    code, _, err = run_cli(
        [
            "--home",
            str(Home.resolve(tmp_path / "h").root),
            "runs",
            "import",
            "pipelines/skills/paper.tar.gz",
        ],
        capsys,
    )
    assert code == 2 and "is not one of task runs" in err, err


def test_the_permutation_test_gives_the_exact_p_of_a_few_seeds_a_side():
    """3 against 3, every seed of one line above the other's: one split of 20, p = 0.05 (0.10
    two-sided); 10 against 10: one of 184,756; beyond the exact limit, Monte Carlo's
    (k + 1) / (n + 1); lines that overlap get a p that says so."""
    from workbench.report.statistics import PERMUTATION_DRAWS, permutation_p

    assert permutation_p([0.8, 0.9, 0.85], [0.1, 0.2, 0.0]) == pytest.approx(1 / 20)
    assert permutation_p([0.8, 0.9, 0.85], [0.1, 0.2, 0.0], "two-sided") == pytest.approx(0.1)
    assert permutation_p([0.1, 0.2, 0.0], [0.8, 0.9, 0.85]) == pytest.approx(1.0)
    assert permutation_p(np.arange(10, 20), np.arange(10)) == pytest.approx(1 / 184_756)
    assert permutation_p(np.arange(11, 22), np.arange(11)) == pytest.approx(
        1 / (PERMUTATION_DRAWS + 1)
    )
    overlapping = permutation_p([0.40, 0.70, 0.61], [0.34, 0.42, 0.51])
    assert 0.05 < overlapping < 0.5


def test_the_reports_interval_covers_less_than_95_percent_below_ten_seeds():
    """The simulation `bench intervals` prints: at 3 seeds the bootstrap interval of the
    mean is the seeds' range and covers the true mean in about 3 of 4 lines (1 - 2 / 2^3),
    so the report gives none below 5 seeds; it nears 95 % only with more seeds."""
    from workbench.report.statistics import aggregates_with_intervals, interval_coverage

    assert np.isnan(aggregates_with_intervals(np.array([0.55, 0.62, 0.58]))["mean_low"])
    coverage = {seeds: interval_coverage(seeds, 4_000) for seeds in (3, 5, 10)}
    assert coverage[3] == pytest.approx(0.75, abs=0.03)
    assert coverage[3] < coverage[5] < coverage[10] < 0.95


def test_a_figure_is_the_same_whatever_run_ids_its_home_gave_the_runs(tmp_path):
    """The same curves under other MLflow run ids (every home that imports a bundle draws
    them anew): the same band, the same PNG."""
    import io

    from workbench.report.figures import draw_curves

    rng = np.random.default_rng(0)
    rows = [
        {
            "task": "workbench/PickAndMove-v0",
            "method": method,
            "seed": seed,
            "epoch": epoch,
            "success": float(rng.random()),
            "env_steps": 1000.0 * epoch,
        }
        for method in ("her", "herlase")
        for seed in range(4)
        for epoch in range(1, 6)
    ]
    curves = pd.DataFrame(rows)

    def png(run_ids: list[str]) -> bytes:
        named = curves.assign(
            run_id=[
                run_ids[(r["method"] == "herlase") * 4 + r["seed"]] for _, r in curves.iterrows()
            ]
        )
        figure = draw_curves(named)
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", dpi=60, metadata={"Software": None})
        return buffer.getvalue()

    ids = [f"{i:032x}" for i in range(8)]
    assert png(ids) == png(ids[::-1])


def test_a_report_figure_is_the_same_bytes_in_each_format_when_drawn_again(tmp_path):
    """PNG, SVG and PDF of the same curves drawn twice: the same bytes (no creation date,
    no random SVG ids), so a report redrawn from the same bundles diffs clean."""
    from workbench.report.figures import curve_figure

    curves = pd.DataFrame(
        {"task": "workbench/PickAndMove-v0", "method": "her", "seed": seed, "epoch": epoch}
        | {"run_id": f"r{seed}", "success": 0.1 * epoch + 0.05 * seed, "env_steps": 1e3 * epoch}
        for seed in range(2)
        for epoch in range(1, 4)
    )
    drawings = []
    for folder in (tmp_path / "a", tmp_path / "b"):
        folder.mkdir()
        drawings.append(curve_figure(curves, folder / "f"))
    first, second = drawings
    assert [p.suffix for p in first] == [".png", ".svg", ".pdf"]
    for one, other in zip(first, second, strict=True):
        assert one.read_bytes() == other.read_bytes(), one.name


def test_the_aggregate_figure_sets_each_line_across_the_tasks_in_its_own_colour():
    """rliable's aggregate view: an IQM bar per line that ran every task (a line missing one is
    left out), in the line's own colour, a profile per line and HERLASE's P(improvement) over
    each other line; none for one task."""
    grid = {
        "PickAndMove-v0": {"her": 3, "herlase-K1": 3, "pas-K1": 3},
        "PutAInsideB-v0": {"her": 3, "herlase-K1": 3},
    }
    curves = _grid_curves(grid)
    curves["success"] += 0.3 * curves["method"].eq("herlase-K1") + 0.01 * curves["seed"]
    runs = per_seed_summary(curves)
    figure = draw_aggregates(runs, "final", "herlase-K1")
    iqm_axis, profile_axis, improvement_axis = figure.axes[:3]
    assert [t.get_text() for t in iqm_axis.get_yticklabels()] == ["HERLASE", "HER"]
    bars = [to_hex(bar.get_facecolor()[:3]) for bar in iqm_axis.patches]
    assert bars == [line_look("herlase-K1").colour, line_look("her").colour]
    assert [line.get_label() for line in profile_axis.get_lines()] == ["HER", "HERLASE"]
    assert [t.get_text() for t in improvement_axis.get_yticklabels()] == ["HERLASE"]
    plt.close(figure)
    one_task = per_seed_summary(curves[curves["task"] == "workbench/PickAndMove-v0"])
    assert draw_aggregates(one_task, "final", "herlase-K1") is None

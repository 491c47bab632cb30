"""The benchmark commands print one JSON object with the machine and the measured figures."""

from __future__ import annotations

import json

from tests.conftest import run_cli


def test_bench_learn_prints_the_curve(capsys):
    args = [
        "bench",
        "learn",
        "--env",
        "FetchReach-v4",
        "--epochs",
        "2",
        "--json",
        "episodes_per_epoch=2",
        "eval_episodes=2",
    ]
    code, out, err = run_cli(args, capsys)
    assert code == 0
    report = json.loads(out)
    assert len(report["test_success"]) == 2
    assert report["machine"]["cores"] >= 1 and "torch" in report["machine"]
    assert "epoch   2/2" in err


def test_bench_pas_learns_over_oracle_skills_and_prints_the_curve(capsys):
    args = ["bench", "pas", "--method", "pas", "--epochs", "2", "--json"]
    args += ["--env-kwarg", "in_hand_probability=1", "--env-kwarg", "distance_threshold=10"]
    args += ["train.episode_length=5", "train.episodes_per_epoch=2", "train.eval_episodes=2"]
    code, out, err = run_cli([*args, "macro.choice=scores"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["test_success"] == [1.0, 1.0], "every end counts under a 10 m threshold"
    assert report["config"]["macro"]["choice"] == "scores" and report["method"] == "pas"
    assert report["config"]["env_kwargs"] == {"in_hand_probability": 1, "distance_threshold": 10}
    assert report["machine"]["cores"] >= 1 and "epoch   2/2" in err


def test_bench_envs_reports_speed_against_the_physics_limit(capsys):
    args = [
        "bench",
        "envs",
        "--json",
        "--env",
        "workbench/Transit-v0",
        "--steps",
        "60",
        "--episodes",
        "2",
    ]
    code, out, _ = run_cli(args, capsys)
    assert code == 0
    report = json.loads(out)
    row = report["envs"]["workbench/Transit-v0"]
    assert row["steps_per_s"] > 0 and row["physics_limit_steps_per_s"] > 0
    assert row["steps_per_s_parallel"] > 0
    assert row["scripted_success"] == 1.0
    reference = report["envs"]["reference"]
    assert reference["env"] == "FetchPickAndPlace-v4" and reference["normalised_to_substeps"] == 75

"""The benchmark commands print one JSON object with the machine and the measured figures."""

from __future__ import annotations

import json

import pytest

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


@pytest.mark.slow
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


HORIZON = 4


def three_stored_episodes(marked=None):
    """A Pick and Move buffer of three 4-step episodes: in hand; on the table and never
    touched; on the table, lifted to the goal at step 2 (the gripper 10 cm above the object at
    the table starts)."""
    import numpy as np

    from workbench.envs import make_env
    from workbench.envs.robot import ObservationLayout
    from workbench.rl.her_buffer import HerReplayBuffer

    env = make_env("workbench/PickAndMove-v0").unwrapped
    obs = np.zeros((3, HORIZON + 1, 25), np.float32)
    obs[:, :, ObservationLayout.OBJECT_POS] = [1.3, 0.75, 0.425]
    obs[1:, 0, ObservationLayout.OBJECT_REL] = [0.0, 0.0, 0.1]  # gripper 10 cm above
    obs[2, 2:, ObservationLayout.OBJECT_POS.stop - 1] = 0.525  # lifted 10 cm
    achieved = obs[:, :, ObservationLayout.OBJECT_POS].copy()
    goal = np.tile(np.array([1.3, 0.75, 0.525], np.float32), (3, HORIZON, 1))
    buffer = HerReplayBuffer(8, HORIZON, 25, 3, 4, env.compute_reward)
    actions = np.zeros((3, HORIZON, 4), np.float32)
    buffer.add_episodes(obs, achieved, goal, actions, None, marked)
    return buffer


def test_grasp_gap_counts_the_table_starts_that_lift_and_solve():
    """The diagnosis counts one table start lifted and solved of two."""
    from workbench.bench.grasp_gap import _data

    epochs = [{"test/success_rate": 0.0, "explore/skill_step_fraction": 0.5}]
    data = _data(three_stored_episodes(), episodes_per_epoch=3, epochs=epochs)
    assert (data["table_starts"], data["table_starts_lifted"], data["table_starts_solved"]) == (
        2,
        1,
        1,
    )
    assert data["per_epoch"][0]["lifted_fraction"] == 0.5


def test_grasp_gap_counts_the_goals_reached_before_their_step():
    """Relabelled with the final goal: the untouched table start's relabelled samples (half
    of its samples) and the lifted one's samples after the lift (half) are rewarded whatever
    the action."""
    import numpy as np

    from workbench.bench.grasp_gap import _relabelling
    from workbench.rl.config import DDPGConfig, NetworkConfig
    from workbench.rl.ddpg import DDPGAgent

    agent = DDPGAgent(25, 3, 4, NetworkConfig(hidden=[8]), DDPGConfig())
    found = _relabelling(three_stored_episodes(), agent, 0.98, rng_seed=0, samples=8000)
    to_go = [-(1 - 0.98 ** (HORIZON - t)) / 0.02 for t in range(HORIZON)]  # never reached
    assert found["return_to_go_unlifted"] == pytest.approx(np.mean(to_go), abs=0.1)
    assert found["trivially_rewarded_fraction"] == pytest.approx(0.5, abs=0.03)


def test_grasp_gap_clones_the_solved_episodes_by_who_acted():
    """Only the lifted episode ends at its goal: its four steps are cloned whole, and split
    into the one a skill executed and the three the policy did."""
    import numpy as np

    from workbench.bench.grasp_gap import _solved_cloning
    from workbench.run_config import TaskRunConfig

    marked = np.zeros((3, HORIZON), bool)
    marked[:, 0] = True
    run = TaskRunConfig(env="workbench/PickAndMove-v0", method="herlase")
    found = _solved_cloning(three_stored_episodes(marked=marked), run, episodes=2, updates=3)
    assert (found["solved_episodes"], found["solved_table_starts"]) == (1, 1)
    assert [found[steps]["steps"] for steps in ("all", "skills", "policy")] == [4, 1, 3]
    assert {found[steps]["episodes"] for steps in ("all", "skills", "policy")} == {2}


@pytest.mark.slow
def test_a_profiles_budget_is_broken_down_part_by_part_and_projected(monkeypatch):
    """Two tiny epochs of HER and of HERLASE run side by side, of a profile of three: each
    part of the loop in ms per env step, the parts adding up to the measured wall time, the
    physics and the update among them, the search in HERLASE's alone, and the profile's whole
    run projected from the epochs measured."""
    from tests.conftest import tiny_library
    from workbench.bench import train_speed
    from workbench.pipeline.profile import PipelineConfig

    monkeypatch.setattr(train_speed.os, "cpu_count", lambda: 2)
    tiny = {"epochs": 3, "episodes_per_epoch": 4, "cycles": 2, "updates_per_cycle": 2}
    config = PipelineConfig(
        experiment="e", tasks=["workbench/PickAndMove-v0"], train={**tiny, "eval_episodes": 2}
    )
    rows = train_speed.bench_budget(
        config, "workbench/PickAndMove-v0", ["her", "herlase"], tiny_library, epochs=2
    )
    her, herlase = rows["her"], rows["herlase"]
    assert her["runs_side_by_side"] == 2 and her["env_steps_measured"] == 2 * 4 * 50
    for row in (her, herlase):
        parts = row["ms_per_step"]
        assert sum(v for k, v in parts.items() if k != "total") == pytest.approx(
            parts["total"], abs=0.01
        )
        assert parts["env/physics"] > 0 and parts["update/gradient"] > 0
        assert parts["evaluation"] > 0 and parts["other"] < 0.2 * parts["total"]
        assert row["projected_seconds_per_run"] == pytest.approx(
            3 * row["seconds_per_epoch"], abs=0.2
        )
    assert herlase["ms_per_step"]["act/search"] > 0 and "act/search" not in her["ms_per_step"]
    assert herlase["skill_step_fraction"] > 0 and herlase["search_ms_per_call"] > 0


def test_bench_clone_imitates_the_scripted_controller_from_the_table(capsys):
    """A few scripted table starts and a few hundred cloning steps: the demonstrations solve
    the task, the cloning loss falls, and the cloned actor goes to the object (an untrained
    one stays where it starts, 14-40 cm away)."""
    args = ["bench", "clone", "--env", "workbench/PutAInsideB-v0", "--demos", "10"]
    code, out, err = run_cli([*args, "--updates", "300", "--episodes", "4", "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["demo_episodes"] == 10 and report["demo_success"] >= 0.9
    assert report["loss_last_100"] < 0.5 * report["loss_first_100"]
    assert report["closest_approach_m"] < 0.05
    assert "cpu_vector_extensions" in report["machine"]


def test_bench_search_refuses_a_device_it_cannot_use(tmp_path, capsys):
    args = ["--home", str(tmp_path / "home"), "bench", "search", "--device", "tpu"]
    code, _, err = run_cli(args, capsys)
    assert code == 2 and "invalid value for '--device': 'tpu'" in err
    assert len(err.strip().splitlines()) == 1


def test_bench_explore_counts_each_skills_calls_where_the_schedule_plans():
    """At the run's start (eps 1) the skills act on every step and each search's call is
    counted under its skill; at its end (eps 0.001) no search runs and no call is counted."""
    from tests.conftest import tiny_library
    from workbench.bench.exploration import explore_from_starts
    from workbench.run_config import TaskRunConfig

    run = TaskRunConfig(
        env="workbench/PickAndMove-v0",
        method="herlase",
        skill_set="K1",
        env_kwargs={"in_hand_probability": 0.0},
    )
    start = explore_from_starts(run, tiny_library(), episodes=2, progress=0.0)
    end = explore_from_starts(run, tiny_library(), episodes=2, progress=1.0)
    assert start["skill_step_fraction"] == 1.0 and start["searches_per_episode"] >= 1
    calls = sum(row["calls"] for row in start["skills"].values())
    assert 1 <= calls <= 2 * start["searches_per_episode"]
    assert set(start["skills"]) <= {"transit", "grasp", "transfer"}
    assert all(0 <= row["reached_subgoal"] <= 1 for row in start["skills"].values())
    assert end["skill_step_fraction"] == 0.0 and end["skills"] == {}
    assert set(start["episodes_that"]) == {"reached", "held", "lifted", "solved_once", "solved"}
    assert start["episodes_that"]["solved_once"] >= start["episodes_that"]["solved"]


def test_bench_explore_refuses_a_skill_set_it_does_not_know(tmp_path, capsys):
    args = ["--home", str(tmp_path / "home"), "bench", "explore", "--skill-set", "K4"]
    code, _, err = run_cli(args, capsys)
    assert code == 2 and "invalid value for '--skill-set': 'K4' (allowed: K1, K2, K3)" in err
    assert len(err.strip().splitlines()) == 1


def test_bench_intervals_prints_coverage_and_the_smallest_p_per_seed_count(capsys):
    code, out, err = run_cli(["bench", "intervals", "--trials", "2000", "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    rows = {row["seeds"]: row for row in report["rows"]}
    assert sorted(rows) == [3, 5, 10] and "cpu" in report["machine"]
    assert rows[3]["smallest_permutation_p"] == 0.05
    assert 0.7 < rows[3]["coverage"] < rows[10]["coverage"] < 0.95


def test_the_projected_makespan_counts_waves_of_runs():
    """The paper's 158 runs on 50 2-core nodes: 100 slots, two waves; the executor's
    overhead per stage is paid once a wave."""
    from workbench.bench.cluster import projected_makespan

    row = projected_makespan(158, 1100.0, 30.0, 50, 2)
    assert (row["slots"], row["waves"]) == (100, 2)
    assert (row["ideal_s"], row["makespan_s"]) == (2200.0, 2260.0)
    assert projected_makespan(158, 1100.0, 0.0, 1, 2)["waves"] == 79

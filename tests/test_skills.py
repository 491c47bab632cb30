"""The skill library: abstractions, termination, outcome collection, T and u, the stages."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tests.conftest import TINY_LIBRARY, run_cli, synthetic_records, task_env, untrained_skill
from workbench.envs.tasks import Grasp, Transfer, Transit
from workbench.models.fit import fit_skill_model, roc_auc
from workbench.models.skill_model import SkillModelConfig
from workbench.pipeline.identity import identity_values
from workbench.skills.collect import RECORD_FIELDS, CollectConfig, collect_outcomes
from workbench.skills.library import SKILLS

SKILL_TASKS = {"transit": Transit(), "grasp": Grasp(), "transfer": Transfer()}


@pytest.mark.parametrize("name", list(SKILLS))
def test_projection_is_the_skill_scenes_observation(name):
    """A skill's state, projected from a task observation, is what its own scene observes of
    the same physical state; its achieved part is what its own scene calls achieved."""
    env = task_env("workbench/PutAInsideB-v0", seed=3)
    obs = env._observation()["observation"]
    skill_view = SKILL_TASKS[name]
    np.testing.assert_allclose(SKILLS[name].state(obs), skill_view.observe(env.arm), atol=1e-9)
    np.testing.assert_allclose(
        obs[SKILLS[name].achieved], skill_view.achieved_goal(env.arm), atol=1e-9
    )


@pytest.mark.parametrize("start", ["workbench/Transfer-v0", "workbench/PickAndMove-v0"])
def test_gripperless_skills_leave_the_fingers_as_they_are(start):
    """Transit and transfer act in 3-D; mapped into the task's 4-D action the fingers keep
    holding a held object, and open ones stay open."""
    for name in ("transit", "transfer"):
        env = task_env(start, seed=1)
        skill = untrained_skill(name)
        obs = env._observation()["observation"]
        opening = obs[9:11].sum()  # each finger may slide, the gap between them stays
        for _ in range(5):
            action = skill.act(obs[None], env.goal[None].astype(np.float32))[0]
            assert action.shape == (4,)
            obs = env.step(action)[0]["observation"]
        assert abs(obs[9:11].sum() - opening) < 0.004


def test_skills_that_control_the_gripper_pass_their_action_through():
    skill = untrained_skill("grasp")
    obs = task_env()._observation()["observation"][None].astype(np.float32)
    goal = np.zeros((1, 3), np.float32)
    np.testing.assert_array_equal(skill.act(obs, goal), skill.agent.act(obs, goal))


def test_termination_fires_on_each_condition():
    skill = untrained_skill("transit")
    obs = np.zeros((4, 25), np.float32)
    obs[:, 0:3] = [1.2, 0.7, 0.5]
    goals = np.tile([1.4, 0.7, 0.5], (4, 1)).astype(np.float32)
    goals[0] = [1.205, 0.7, 0.5]  # within transit's 2 cm
    steps = np.array([1, skill.spec.step_limit, 1, 1])
    task_success = np.array([0, 0, 1, 0])
    np.testing.assert_array_equal(
        skill.terminated(obs, goals, steps, task_success), [True, True, True, False]
    )


def test_goal_spaces():
    generator = torch.Generator().manual_seed(0)
    states = torch.as_tensor(
        np.stack([task_env(seed=s)._observation()["observation"] for s in range(4)]),
        dtype=torch.float32,
    )
    task_goals = torch.full((4, 3), 0.5)
    grasp = SKILLS["grasp"].sample_goals(states, task_goals, "uniform", generator)
    lift = grasp[:, 2] - states[:, 5]
    assert torch.allclose(grasp[:, :2], states[:, 3:5])
    assert ((lift >= Grasp.lift_range[0]) & (lift <= Grasp.lift_range[1])).all()
    near = SKILLS["transit"].sample_goals(states, task_goals, "state_biased", generator)
    assert ((near - states[:, 3:6]).abs() <= 0.03 + 1e-6).all()
    box = SKILLS["transfer"].sample_goals(states, task_goals, "uniform", generator)
    assert (
        (box >= torch.tensor(Transfer.goal_low)) & (box <= torch.tensor(Transfer.goal_high))
    ).all()


def test_collection_writes_the_records_fitting_reads():
    library = [untrained_skill(name, seed) for seed, name in enumerate(SKILLS)]
    config = CollectConfig(records=10, n_envs=4, warmup_probability=1.0)
    saved = []
    records = collect_outcomes(library[1], library, config, seed=0, save=saved.append)
    assert set(records) == set(RECORD_FIELDS)
    assert records["start"].shape == (10, 25) and records["final"].shape == (10, 25)
    assert records["subgoal"].shape == (10, 3)
    assert ((records["steps"] >= 0) & (records["steps"] <= SKILLS["grasp"].step_limit)).all()
    assert not np.allclose(records["start"], records["final"])
    config = SkillModelConfig(successor_hidden=[16], success_hidden=[8], max_epochs=2)
    _, metrics = fit_skill_model(records, config, seed=0)
    assert {"rmse_cm/object/model", "rmse_cm/object/nothing_moves", "success/brier"} <= set(metrics)


def test_collection_resumes_exactly_from_its_checkpoint():
    library = [untrained_skill(name, seed) for seed, name in enumerate(SKILLS)]
    config = CollectConfig(records=12, n_envs=3, checkpoint_every=2)
    saved = []
    whole = collect_outcomes(library[0], library, config, seed=5, save=saved.append)
    resumed = collect_outcomes(library[0], library, config, seed=5, checkpoint=saved[0])
    for key in RECORD_FIELDS:
        np.testing.assert_array_equal(whole[key], resumed[key])


def test_successor_and_success_models_fit_synthetic_outcomes():
    records = synthetic_records(2000)
    config = SkillModelConfig(
        successor_hidden=[64, 64],
        success_hidden=[32, 32],
        successor_lr=3e-3,
        success_lr=3e-3,
        batch_size=128,
        max_epochs=40,
        patience=5,
    )
    model, metrics = fit_skill_model(records, config, seed=0)
    assert metrics["rmse_cm/object/model"] < 0.2 * metrics["rmse_cm/object/nothing_moves"]
    assert metrics["rmse_cm/object/model"] < 5.0  # of ~57 cm for "nothing moves"
    assert metrics["success/auc"] > 0.98
    states = torch.as_tensor(records["start"][:5])
    goals = torch.as_tensor(records["subgoal"][:5])
    predicted, probability = model.predict(states, goals)
    assert predicted.shape == (5, 25) and probability.shape == (5,)
    assert ((probability >= 0) & (probability <= 1)).all()


def test_successor_fitted_on_successes_predicts_them_and_not_the_mean():
    """Bimodal outcomes: a success leaves the object at the sub-goal, a failure flings it
    somewhere at random. T fitted on all records predicts a blend; T fitted on the successes
    predicts where the object ends when the skill works (what a search keeps, u > 0.5)."""
    records = synthetic_records(2000)
    failed = records["success"] < 0.5
    rng = np.random.default_rng(1)
    records["final"][:, 3:6] = records["subgoal"]
    records["final"][failed, 3:6] = rng.uniform(-1, 1, (int(failed.sum()), 3))
    config = SkillModelConfig(
        successor_hidden=[64, 64],
        success_hidden=[8],
        successor_lr=3e-3,
        max_epochs=40,
    )
    _, on_all = fit_skill_model(records, config, seed=0)
    config.successor_data = "successes"
    _, on_successes = fit_skill_model(records, config, seed=0)
    key = "rmse_cm/object/model_on_successes"
    assert on_successes[key] < 0.4 * on_all[key]  # measured: 9.9 against 38.4 cm
    assert on_successes["success/auc"] == on_all["success/auc"], "u is fitted on all records"
    assert "successor_data" not in identity_values(SkillModelConfig()), (
        "its default: no identity moves"
    )


def test_roc_auc():
    assert roc_auc(np.array([0, 0, 1, 1]), np.array([0.1, 0.2, 0.3, 0.4])) == 1.0
    assert roc_auc(np.array([0, 1, 0, 1]), np.array([0.5, 0.5, 0.5, 0.5])) == 0.5
    assert np.isnan(roc_auc(np.ones(3), np.ones(3)))


@pytest.mark.slow
def test_skills_commands_run_the_library_stages_and_report(tmp_path, capsys):
    home = str(tmp_path / "home")
    code, _, err = run_cli(["--home", home, "skills", "fit", "smoke", *TINY_LIBRARY], capsys)
    assert code == 0, err
    stage_dirs = [p for p in (tmp_path / "home" / "stages").iterdir() if p.name != ".locks"]
    assert len([p for p in stage_dirs if (p / "manifest.json").is_file()]) == 9
    rollouts = sorted((tmp_path / "home" / "stages").glob("*/rollouts/epoch0001_test.npz"))
    assert len(rollouts) == 3, "each skill's training records its test rollout"
    with np.load(rollouts[0], allow_pickle=False) as record:
        assert record["poses"].ndim == 3 and len(record["labels"]) == len(record["actions"])
    code, out, err = run_cli(
        ["--home", home, "skills", "report", "smoke", "--json", *TINY_LIBRARY], capsys
    )
    assert code == 0, err
    report = json.loads(out)
    assert set(report["skills"]) == set(SKILLS)
    for row in report["skills"].values():
        assert row["records"] == 6 and row["eval_episodes"] == 2
        assert 0.0 <= row["test_success"] <= 1.0
        assert "rmse_cm/object/linear" in row and "success/brier" in row

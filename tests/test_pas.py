"""PAS and HER-PAS: bounded actions, macro rewards, hindsight relabelling, exact resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.test_skills import untrained_skill
from tests.test_trainer import one_thread  # noqa: F401  (fixture)
from workbench.models.skill_model import SkillModel, SkillModelConfig
from workbench.pipeline.profile import TaskRunConfig
from workbench.rl.config import TrainConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.pas import choose, invert_gradients, macro_columns, run_macro_episode, train_pas
from workbench.rl.vec_env import LockstepGoalEnvs
from workbench.skills.loaded import SkillLibrary

NAMES = ("transit", "grasp", "transfer")


def library() -> SkillLibrary:
    small = SkillModelConfig(successor_hidden=[8], success_hidden=[8])
    return SkillLibrary(
        {name: untrained_skill(name, seed) for seed, name in enumerate(NAMES)},
        {name: SkillModel(25, 3, small) for name in NAMES},
    )


def test_inverted_gradients_shrink_towards_the_bounds_and_push_back_beyond():
    actions = torch.tensor([0.0, 0.9, -0.9, 1.2], requires_grad=True)
    invert_gradients(actions).sum().mul(-1).backward()  # loss -a: every gradient says "increase"
    np.testing.assert_allclose(actions.grad, [-0.5, -0.05, -0.95, 0.1], atol=1e-6)


def test_choice_takes_the_best_score_and_its_parameters():
    action = np.array([[0.1, 0.7, -0.2, *[0.0] * 3, 1.0, -1.0, 0.0, *[0.5] * 3]])
    skill, unit = choose(action, 3)
    assert skill[0] == 1
    np.testing.assert_allclose(unit[0], [1.0, 0.0, 0.5])


def test_macro_rewards_sum_the_steps_and_hindsight_rerewards_every_step():
    envs = LockstepGoalEnvs("workbench/PickAndMove-v0", 2, seed=3)
    skills, _ = library().select("K1")
    rng = np.random.default_rng(0)
    episode = run_macro_episode(
        envs, skills, lambda o, g: rng.uniform(-1, 1, (len(o), 12)).astype(np.float32)
    )
    transitions = episode["transitions"]
    assert sum(len(t["rewards"]) for t in transitions) == 2 * envs.horizon
    columns = macro_columns(transitions, 0.98)
    first = transitions[0]
    k = len(first["rewards"])
    assert columns["discount"][0] == pytest.approx(0.98**k)
    assert columns["reward"][0] == pytest.approx(sum(first["rewards"]))
    goals = np.stack([episode["final_achieved"][t["env"]] for t in transitions])
    relabelled = macro_columns(transitions, 0.98, goals, envs.compute_reward)
    np.testing.assert_array_equal(relabelled["goal"], goals)
    last = [i for i, t in enumerate(transitions) if t["env"] == 0][-1]
    assert relabelled["reward"][last] > columns["reward"][last] - 1e-6
    assert transitions[last]["achieved"][-1] == pytest.approx(goals[last])
    steps = np.stack(transitions[last]["achieved"])
    expected = envs.compute_reward(steps, np.repeat(goals[last][None], len(steps), 0), {})
    assert relabelled["reward"][last] == pytest.approx(float(expected.sum()))
    assert expected[-1] == 0.0, "the episode's final step achieves the relabelled goal"
    envs.close()


def pas_run(method: str, epochs: int) -> TaskRunConfig:
    train = TrainConfig(
        epochs=epochs, episodes_per_epoch=4, cycles=4, updates_per_cycle=5, eval_episodes=2
    )
    return TaskRunConfig(env="workbench/PickAndMove-v0", method=method, train=train)


@pytest.mark.parametrize("method", ["pas", "her_pas"])
def test_pas_runs_resume_exactly(method):
    skills = library()
    whole = InMemoryContext()
    train_pas(pas_run(method, 2), whole, skills)
    parted = InMemoryContext()
    train_pas(pas_run(method, 1), parted, skills)
    buffer_after_one = len(parted.checkpoint["buffer"]["obs"])
    train_pas(pas_run(method, 2), parted, skills)
    for key in ("train/critic_loss", "test/success_rate", "explore/macro_steps_per_episode"):
        assert parted.metrics[1][key] == whole.metrics[1][key], key
    macro_steps = whole.metrics[0]["explore/macro_steps_per_episode"] * 4
    if method == "pas":
        assert buffer_after_one == pytest.approx(macro_steps)
    else:  # failed episodes are stored again, relabelled
        assert buffer_after_one > macro_steps

"""PAS and HER-PAS: bounded actions, macro rewards, hindsight relabelling, exact resume."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from tests.conftest import untrained_skill
from workbench.methods import train
from workbench.methods.pas.config import MacroConfig
from workbench.methods.pas.trainer import (
    MacroAgent,
    choose,
    evaluate_pas,
    hindsight_goals,
    invert_gradients,
    macro_columns,
    run_macro_episode,
)
from workbench.models.skill_model import SkillModel, SkillModelConfig
from workbench.rl.config import DDPGConfig, NetworkConfig, TrainConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.trainer import evaluate, start_seeds
from workbench.rl.vec_env import LockstepGoalEnvs
from workbench.run_config import TaskRunConfig
from workbench.skills.loaded import SkillLibrary
from workbench.skills.scripted import scripted_library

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


def macro_agent(**macro) -> MacroAgent:
    torch.manual_seed(0)
    return MacroAgent(25, 3, 12, NetworkConfig(), DDPGConfig(), macro=MacroConfig(**macro))


def test_gumbel_softmax_shows_the_critic_a_one_hot_and_trains_the_logits():
    agent = macro_agent(choice="gumbel_softmax")
    obs, goal = np.random.default_rng(0).normal(size=(2, 64, 25)), np.zeros((64, 3))
    explored = agent.explore(obs[0], goal, 0.2, 0.3, np.random.default_rng(1))
    np.testing.assert_array_equal(np.sort(explored[:, :3], axis=1), [[0, 0, 1]] * 64)
    assert len(np.unique(explored[:, :3].argmax(1))) == 3, "the choice is sampled"
    greedy = agent.act(obs[0], goal)
    np.testing.assert_array_equal(greedy[:, :3].sum(1), 1.0)
    actions = agent.policy_actions(agent.inputs(obs[1], goal))
    np.testing.assert_array_equal(actions[:, :3].detach().sum(1), 1.0)
    agent.critic(agent.inputs(obs[1], goal), actions).mean().backward()
    logits_grad = agent.actor.head.weight.grad[:3]
    assert logits_grad.abs().sum() > 0, "gradients reach the logits straight through"


def test_the_compile_flag_leaves_the_macro_update_eager():
    """``train.ddpg.compile`` (set by authors-code, so by paper) speeds the DDPG + HER
    methods; PAS's update, whose Gumbel draw and inverted gradients' hooks stay eager, is
    built without it (it could not be built under the flag) and its choice still learns."""
    torch.manual_seed(0)
    config = DDPGConfig(compile=True)
    agent = MacroAgent(25, 3, 12, NetworkConfig(), config, macro=MacroConfig())
    assert agent.compile_seconds == 0.0, "nothing compiled"
    obs, goal = np.random.default_rng(0).normal(size=(64, 25)), np.zeros((64, 3))
    actions = agent.policy_actions(agent.inputs(obs, goal))
    agent.critic(agent.inputs(obs, goal), actions).mean().backward()
    assert agent.actor.head.weight.grad[:3].abs().sum() > 0


def test_chosen_params_hide_the_other_skills_parameters_from_the_critic():
    agent = macro_agent(choice="scores", critic_params="chosen")
    raw = torch.tensor([[0.1, 0.7, -0.2, *[0.3] * 3, *[0.5] * 3, *[-0.4] * 3]])
    view = agent.greedy(raw)[0]
    np.testing.assert_allclose(view, [0.1, 0.7, -0.2, 0, 0, 0, 0.5, 0.5, 0.5, 0, 0, 0])
    skill, unit = choose(view[None].numpy(), 3)
    assert skill[0] == 1
    np.testing.assert_allclose(unit[0], [0.75] * 3)


def random_episode(seed: int, commit: int | None = None) -> tuple[LockstepGoalEnvs, dict]:
    """Two Pick and Move envs and one episode of uniformly random macro-actions in them."""
    envs = LockstepGoalEnvs("workbench/PickAndMove-v0", 2, seed=seed)
    skills, _ = library().select("K1")
    rng = np.random.default_rng(0)
    episode = run_macro_episode(
        envs,
        skills,
        lambda o, g: rng.uniform(-1, 1, (len(o), 12)).astype(np.float32),
        commit=commit,
    )
    return envs, episode


def test_a_committed_skill_runs_its_steps_whatever_happens():
    envs, episode = random_episode(seed=3, commit=7)
    for env in range(2):
        lengths = [len(t.rewards) for t in episode.transitions if t.env == env]
        assert lengths == [7] * (envs.horizon // 7) + [envs.horizon % 7]
    envs.close()


def test_future_hindsight_takes_a_goal_reached_at_the_end_of_a_later_call():
    envs, episode = random_episode(seed=4)
    transitions = episode.transitions
    chosen, goals = hindsight_goals(episode, "future", np.random.default_rng(1))
    assert len(chosen) == len(transitions)
    for index, (transition, goal) in enumerate(zip(transitions, goals, strict=True)):
        ends = [t.achieved[-1] for t in transitions[index:] if t.env == transition.env]
        assert any(np.array_equal(goal, end) for end in ends)
    own_ends = [t.achieved[-1] for t in transitions]
    assert any(not np.array_equal(g, end) for g, end in zip(goals, own_ends, strict=True))
    envs.close()


def test_macro_rewards_sum_the_steps_and_hindsight_rerewards_every_step():
    envs, episode = random_episode(seed=3)
    transitions = episode.transitions
    assert sum(len(t.rewards) for t in transitions) == 2 * envs.horizon
    columns = macro_columns(transitions, 0.98)
    first = transitions[0]
    k = len(first.rewards)
    assert columns["discount"][0] == pytest.approx(0.98**k)
    assert columns["reward"][0] == pytest.approx(sum(first.rewards))
    goals = np.stack([episode.final_achieved[t.env] for t in transitions])
    relabelled = macro_columns(transitions, 0.98, goals, envs.compute_reward)
    np.testing.assert_array_equal(relabelled["goal"], goals)
    last = [i for i, t in enumerate(transitions) if t.env == 0][-1]
    assert relabelled["reward"][last] > columns["reward"][last] - 1e-6
    assert transitions[last].achieved[-1] == pytest.approx(goals[last])
    steps = np.stack(transitions[last].achieved)
    expected = envs.compute_reward(steps, np.repeat(goals[last][None], len(steps), 0), {})
    assert relabelled["reward"][last] == pytest.approx(float(expected.sum()))
    assert expected[-1] == 0.0, "the episode's final step achieves the relabelled goal"
    envs.close()


def test_done_on_success_ends_the_discount_of_a_macro_step_that_ends_at_its_goal():
    envs, episode = random_episode(seed=3)
    transitions = episode.transitions
    goals = np.stack([episode.final_achieved[t.env] for t in transitions])
    kept = macro_columns(transitions, 0.98, goals, envs.compute_reward)
    done = macro_columns(transitions, 0.98, goals, envs.compute_reward, done_on_success=True)
    at_goal = np.array(
        [
            envs.compute_reward(t.achieved[-1][None], g[None], {})[0] == 0
            for t, g in zip(transitions, goals, strict=True)
        ]
    )
    last = [i for i, t in enumerate(transitions) if t.env == 0][-1]
    assert at_goal[last] and not at_goal.all()
    np.testing.assert_array_equal(done["discount"][at_goal], 0.0)
    np.testing.assert_array_equal(done["discount"][~at_goal], kept["discount"][~at_goal])
    np.testing.assert_array_equal(done["reward"], kept["reward"])
    envs.close()


def pas_run(method: str, epochs: int) -> TaskRunConfig:
    train = TrainConfig(
        epochs=epochs, episodes_per_epoch=4, cycles=4, updates_per_cycle=5, eval_episodes=2
    )
    return TaskRunConfig(env="workbench/PickAndMove-v0", method=method, train=train)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["pas", "her_pas"])
def test_pas_runs_resume_exactly(method):
    skills = library()
    whole = InMemoryContext()
    train(pas_run(method, 2), whole, skills)
    parted = InMemoryContext()
    train(pas_run(method, 1), parted, skills)
    buffer_after_one = len(parted.checkpoint["buffer"]["obs"])
    train(pas_run(method, 2), parted, skills)
    for key in ("train/critic_loss", "test/success_rate", "explore/macro_steps_per_episode"):
        assert parted.metrics[2][key] == whole.metrics[2][key], key
    macro_steps = whole.metrics[1]["explore/macro_steps_per_episode"] * 4
    if method == "pas":
        assert buffer_after_one == pytest.approx(macro_steps)
    else:  # failed episodes are stored again, relabelled
        assert buffer_after_one > macro_steps


def test_a_pas_policy_meets_the_seeded_starts_a_primitive_policy_meets():
    """The same list of starts (``start_seeds``) gives a PAS policy and a policy over
    primitive actions the same first states and goals, and another list other ones; each
    episode's steps are kept for its phases."""
    envs = LockstepGoalEnvs("workbench/PickAndMove-v0", 2, seed=5, horizon=4)
    primitive = DDPGAgent(25, 3, 4, NetworkConfig(hidden=[8]), DDPGConfig())
    skills = library().select("K1")[0]
    firsts = []
    for starts_seed in (0, 0, 1):
        starts = start_seeds(starts_seed, 4, len(envs))
        seen: list = []
        evaluate(primitive, envs, 4, seen, starts=starts)
        macro_seen: list = []
        evaluate_pas(macro_agent(), skills, envs, 4, seen=macro_seen, starts=starts)
        assert len(macro_seen) == 4 and macro_seen[0]["success"].shape == (4,)
        for mine, theirs in zip(macro_seen, seen, strict=True):
            np.testing.assert_array_equal(mine["observation"][0], theirs["observation"][0])
            np.testing.assert_array_equal(mine["desired_goal"][0], theirs["desired_goal"][0])
        firsts.append(np.stack([episode["desired_goal"][0] for episode in macro_seen]))
    envs.close()
    np.testing.assert_array_equal(firsts[0], firsts[1])
    assert not np.array_equal(firsts[0], firsts[2])


def held_object_run(method: str, epochs: int) -> TaskRunConfig:
    """Pick and Move with the object in hand, 10-step episodes and a 15 cm threshold: one
    call, transfer towards the goal, solves it."""
    train = TrainConfig(epochs=epochs, episode_length=10, updates_per_cycle=8, eval_episodes=20)
    return TaskRunConfig(
        env="workbench/PickAndMove-v0",
        env_kwargs={"in_hand_probability": 1.0, "distance_threshold": 0.15},
        method=method,
        train=train,
    )


@pytest.mark.slow
@pytest.mark.parametrize("method", ["pas", "her_pas"])
def test_pas_learns_to_carry_a_held_object_with_oracle_skills(method):
    run = held_object_run(method, epochs=12)
    skills = scripted_library()
    torch.manual_seed(1)
    agent = MacroAgent(25, 3, 12, NetworkConfig(), DDPGConfig(), macro=run.macro)
    envs = LockstepGoalEnvs(
        run.env, 2, seed=100_000, horizon=10, variant="test", env_kwargs=run.env_kwargs
    )
    untrained, _ = evaluate_pas(agent, skills.select("K1")[0], envs, 20)
    envs.close()
    ctx = InMemoryContext()
    train(run, ctx, skills)
    learned = np.mean([ctx.metrics[epoch]["test/success_rate"] for epoch in range(9, 13)])
    print(f"{method}: untrained {untrained:.2f}, epochs 9-12 {learned:.2f}")
    assert learned >= untrained + 0.3, (untrained, learned)


def test_evaluate_runs_a_pas_policy_with_its_stages_skill_library(tmp_path, capsys):
    """``workbench evaluate`` on a PAS stage: the meta-controller and the skills named in the
    stage's manifest act (every end counts under a 10 m threshold), their episodes' phases
    and rows kept; a PAS policy file away from its stage folder is refused with the
    reason."""
    import json
    import shutil

    from tests.conftest import run_cli
    from workbench.models.skill_model import MODEL_FILE, save_skill_model
    from workbench.pipeline.artifacts import MANIFEST, write_json
    from workbench.pipeline.stages import TASK_RUN_KIND
    from workbench.rl.policy_file import POLICY_FILE, save_policy

    stages, skills = tmp_path / "home" / "stages", library()
    inputs = {}
    for index, name in enumerate(NAMES):
        skill = skills.skills[name]
        train, fit = stages / f"{index:016x}", stages / f"{index + 8:016x}"
        train.mkdir(parents=True)
        fit.mkdir()
        checkpoint = {"agent": skill.agent.state_dict(), "history": [], "epoch": 1, "env_steps": 1}
        dims = (len(skill.spec.state_indices), 3, 4 if skill.spec.controls_gripper else 3)
        save_policy(train / POLICY_FILE, skill.spec.env_id, dims, TrainConfig(), checkpoint)
        save_skill_model(fit / MODEL_FILE, name, skills.models[name])
        inputs |= {f"skills/{name}/train": str(train), f"skills/{name}/fit": str(fit)}
    run = pas_run("pas", 1)
    agent = macro_agent()
    checkpoint = {"agent": agent.state_dict(), "history": [0.0], "epoch": 1, "env_steps": 1}
    identity = "0123456789abcdef"
    policy = stages / identity / POLICY_FILE
    policy.parent.mkdir()
    save_policy(policy, run.env, (25, 3, 12), run.train, checkpoint)
    manifest = {"kind": TASK_RUN_KIND, "config": run.model_dump(mode="json"), "inputs": inputs}
    write_json(policy.parent / MANIFEST, manifest)
    base = ["--home", str(tmp_path / "home"), "evaluate", identity, "--episodes", "4", "--json"]
    code, out, err = run_cli(base + ["--env-kwarg", "distance_threshold=10"], capsys)
    assert code == 0, err
    assert json.loads(out)["success_rate"] == 1.0
    # its low-level steps are kept as a primitive policy's: the phases, a row an episode
    rows = tmp_path / "rows.csv"
    code, out, err = run_cli([*base, "--episodes-csv", str(rows)], capsys)
    assert code == 0, err
    phases = json.loads(out)["phases"]
    assert set(phases) >= {"reached", "held", "lifted", "solved_once"}
    table = pd.read_csv(rows)
    assert len(table) == 4 and {"closest_to_goal_m", "solved_once"} <= set(table.columns)
    alone = tmp_path / "policy.pt"
    shutil.copy(policy, alone)
    code, _, err = run_cli([*base[:3], str(alone)], capsys)
    assert code == 2 and "a PAS policy chooses skills and is evaluated from its finished" in err

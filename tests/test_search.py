"""Look-ahead search: batched per level, pruning, utilities, the chosen path; HERLASE."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.test_skills import task_env, untrained_skill
from workbench.explore.action_noise import ActionNoiseExplorer
from workbench.explore.lookahead import LookaheadConfig, LookaheadExplorer, task_success_test
from workbench.models.skill_model import SkillModel, SkillModelConfig
from workbench.rl.config import NoiseConfig
from workbench.search.lookahead import LookaheadSearch, SearchConfig
from workbench.search.tree import SearchTree

NAMES = ("transit", "grasp", "transfer")


class ScriptedModel(SkillModel):
    """T moves the object to the sub-goal; u is 1 where sub-goal x > 1.3 (else 0), or 1. Counts
    its calls and the rows it was given."""

    def __init__(self, accept_all: bool) -> None:
        super().__init__(25, 3, SkillModelConfig(successor_hidden=[4], success_hidden=[4]))
        self.calls: list[int] = []
        self.accept_x = -np.inf if accept_all else 1.3

    def predict(self, states, subgoals):
        self.calls.append(len(states))
        finals = states.clone()
        finals[:, 3:6] = subgoals
        return finals, (subgoals[:, 0] > self.accept_x).float()


def make_search(accept_all=False, **overrides) -> tuple[LookaheadSearch, list[ScriptedModel]]:
    skills = [untrained_skill(name, seed) for seed, name in enumerate(NAMES)]
    models = [ScriptedModel(accept_all) for _ in NAMES]
    config = SearchConfig(**{"branching_factor": 4, "max_height": 3, **overrides})
    return LookaheadSearch(skills, models, config, torch.Generator().manual_seed(0)), models


def start_state() -> tuple[np.ndarray, np.ndarray]:
    env = task_env(seed=2)
    return env._observation()["observation"].astype(np.float32), env.goal.astype(np.float32)


def test_one_batched_model_call_per_skill_per_level():
    search, models = make_search(accept_all=True)  # prune nothing
    tree = search.plan(*start_state())
    assert len(tree) == 1 + 4 + 16 + 64
    for model in models:
        assert len(model.calls) <= 3  # one per level at most
    assert sum(sum(model.calls) for model in models) == 4 + 16 + 64
    np.testing.assert_array_equal(np.bincount(tree.depth), [1, 4, 16, 64])


def test_pruned_children_are_recorded_and_not_expanded():
    search, _ = make_search()
    tree = search.plan(*start_state())
    pruned = tree.pruned
    assert pruned[1:].any() and (~pruned[1:]).any()
    np.testing.assert_array_equal(pruned, tree.success_prob <= 0.5)
    assert not np.isin(tree.parent, np.flatnonzero(pruned)).any(), "a pruned node was expanded"
    assert (tree.subgoal[~pruned][1:, 0] > 1.3).all()


def test_chosen_path_ends_at_the_best_leaf_and_starts_at_the_root():
    search, _ = make_search(value_weight=1.0, final_weight=1.0)
    state, goal = start_state()
    tree = search.plan(state, goal)
    leaves = np.flatnonzero(~np.isnan(tree.utility))
    best = leaves[np.argmax(tree.utility[leaves])]
    assert tree.path[-1] == best
    assert tree.parent[tree.path[0]] == 0
    for parent, child in zip(tree.path[:-1], tree.path[1:], strict=True):
        assert tree.parent[child] == parent
    # utility = sum of edge values + r_final, r_final = -|predicted object - goal|
    edges = tree.q[tree.path].sum()
    r_final = -np.linalg.norm(tree.state[best, 3:6] - goal)
    assert tree.utility[best] == pytest.approx(edges + r_final, abs=1e-5)
    name, subgoal, predicted = tree.first_step
    assert name == NAMES[tree.skill[tree.path[0]]]
    np.testing.assert_array_equal(subgoal, tree.subgoal[tree.path[0]])
    np.testing.assert_array_equal(predicted, tree.state[tree.path[0]])


def test_authors_last_leaf_choice_and_every_child_pruned():
    search, _ = make_search(choose="last_leaf")
    tree = search.plan(*start_state())
    leaves = np.flatnonzero(~np.isnan(tree.utility))
    assert tree.path[-1] == leaves[-1]
    search, _ = make_search(success_threshold=0.99, max_height=1)
    for model in search.models:
        model.predict = lambda s, g: (s, torch.zeros(len(s)))
    tree = search.plan(*start_state())
    assert tree.first_step is None and len(tree.path) == 0


def test_tree_survives_the_array_round_trip():
    search, _ = make_search()
    tree = search.plan(*start_state())
    again = SearchTree.from_arrays({k: np.asarray(v) for k, v in tree.to_arrays().items()})
    assert again.skill_names == tree.skill_names
    np.testing.assert_array_equal(again.path, tree.path)
    np.testing.assert_array_equal(again.edges(), tree.edges())


def test_grasp_state_availability_offers_only_transfer_when_holding():
    search, _ = make_search(availability="grasp_state", accept_all=True, max_height=1)
    held = task_env("workbench/Transfer-v0", seed=0)._observation()["observation"]
    tree = search.plan(held.astype(np.float32), np.zeros(3, np.float32))
    assert {NAMES[s] for s in tree.skill[1:]} == {"transfer"}
    tree = search.plan(*start_state())
    assert "transfer" not in {NAMES[s] for s in tree.skill[1:]}


def lookahead_explorer(eps: float) -> tuple[LookaheadExplorer, object]:
    search, _ = make_search(accept_all=True, max_height=2)
    env = task_env(seed=4)
    rng = np.random.default_rng(0)
    noise = ActionNoiseExplorer(NoiseConfig(), 4, rng)
    config = LookaheadConfig(eps_start=eps, eps_end=eps)
    success = task_success_test(env.compute_reward, ())
    return LookaheadExplorer(search, config, noise, success, rng, episodes_per_epoch=1), env


def policy(obs, goals):
    return np.zeros((len(obs), 4), np.float32)


def test_herlase_hands_steps_to_skills_until_they_terminate():
    explorer, env = lookahead_explorer(eps=1.0)
    obs = env._observation()
    batch = {k: v[None] for k, v in obs.items()}
    first = explorer.act(batch, policy, 0.0)
    running = explorer.running[0]
    skill = explorer.search.skills[running.skill]
    np.testing.assert_allclose(first, skill.act(batch["observation"], running.subgoal[None]))
    for _ in range(skill.spec.step_limit):
        obs = env.step(first[0])[0]
        batch = {k: v[None] for k, v in obs.items()}
        first = explorer.act(batch, policy, 0.0)
    assert explorer.running.get(0) is not running, "the skill outlived its step limit"
    metrics = explorer.metrics()
    assert metrics["explore/skill_step_fraction"] == 1.0
    assert metrics["explore/plans"] >= 2 and metrics["explore/tree_nodes"] == 4 + 16
    assert "explore/model_error_object_m" in metrics
    explorer.start_episodes(np.array([0]))
    assert not explorer.running


def test_herlase_without_planning_acts_with_the_noisy_policy():
    explorer, env = lookahead_explorer(eps=0.0)
    batch = {k: v[None] for k, v in env._observation().items()}
    explorer.act(batch, policy, 0.5)
    assert not explorer.running
    assert explorer.metrics()["explore/skill_step_fraction"] == 0.0


def test_epsilon_decays_linearly():
    explorer, _ = lookahead_explorer(eps=1.0)
    explorer.config = LookaheadConfig(eps_start=1.0, eps_end=0.001)
    assert explorer.epsilon(0.0) == 1.0
    assert explorer.epsilon(0.5) == pytest.approx(0.5005)
    assert explorer.epsilon(1.0) == pytest.approx(0.001)

"""Look-ahead search: batched per level, pruning, utilities, the chosen path; HERLASE."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from tests.conftest import NAMES, ScriptedModel, synthetic_records, task_env, untrained_skill
from workbench.methods.her.explorer import ActionNoiseExplorer
from workbench.methods.herlase.config import LookaheadConfig
from workbench.methods.herlase.explorer import LookaheadExplorer, task_success_test
from workbench.models.skill_model import SkillModel, SkillModelConfig
from workbench.rl.config import NoiseConfig
from workbench.rl.rollouts import POLICY
from workbench.search.config import SearchConfig
from workbench.search.lookahead import LookaheadSearch
from workbench.search.tree import SearchTree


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
        assert len(model.calls) <= 3 and len(model.successor_calls) <= 3  # one per level
    assert sum(sum(model.calls) for model in models) == 4 + 16 + 64
    np.testing.assert_array_equal(np.bincount(tree.depth), [1, 4, 16, 64])


def test_successor_model_is_asked_only_about_the_children_u_keeps():
    search, models = make_search()  # u prunes every sub-goal with x <= 1.3
    tree = search.plan(*start_state())
    kept = ~tree.pruned[1:]
    assert kept.any() and not kept.all()
    assert sum(sum(m.successor_calls) for m in models) == kept.sum()
    assert np.isnan(tree.state[1:][~kept]).all() and np.isnan(tree.q[1:][~kept]).all()
    assert np.isfinite(tree.state[1:][kept]).all() and np.isfinite(tree.success_prob).all()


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
        model.success_probability = lambda s, g: torch.zeros(len(s))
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
    on_table = task_env("workbench/PutAInsideB-v0", seed=0)  # the test variant's table starts
    on_table.task.in_hand_probability = 0.0
    on_table.reset(seed=0)
    state = on_table._observation()["observation"].astype(np.float32)
    tree = search.plan(state, on_table.goal.astype(np.float32))
    assert "transfer" not in {NAMES[s] for s in tree.skill[1:]}


@pytest.mark.parametrize(
    ("state", "deeper"), [("parent", {"transit", "grasp"}), ("root", {"transfer"})]
)
def test_availability_reads_each_parent_or_the_root_at_every_level(state, deeper):
    """In hand at the root: transfer alone below it. T moves the object out of the gripper:
    read off those predicted states, the next level offers transit and grasp; read off the
    root, as the authors' planner does, transfer again."""
    search, models = make_search(
        availability="grasp_state", availability_state=state, accept_all=True, max_height=2
    )
    for model in models:  # T also leaves the object 30 cm from the gripper: not held

        def final_states(states, subgoals, scripted=model.final_states):
            finals = scripted(states, subgoals)
            finals[:, 6:9] = 0.3
            return finals

        model.final_states = final_states
    held = task_env("workbench/Transfer-v0", seed=0)._observation()["observation"]
    tree = search.plan(held.astype(np.float32), np.zeros(3, np.float32))
    assert {NAMES[s] for s in tree.skill[tree.depth == 1]} == {"transfer"}
    assert {NAMES[s] for s in tree.skill[tree.depth == 2]} == deeper


@pytest.mark.parametrize("reached", [True, False])
def test_a_child_at_the_goal_is_a_leaf_with_goal_leaves(reached):
    """goal_leaves (the authors' planner): a child whose predicted object position passes the
    task's success test is not expanded; with none at the goal the tree grows to H."""
    skills = [untrained_skill(name, seed) for seed, name in enumerate(NAMES)]
    models = [ScriptedModel(accept_all=True) for _ in NAMES]
    config = SearchConfig(branching_factor=3, max_height=3, goal_leaves=True)

    def success(achieved, goals):
        return np.full(len(achieved), reached)

    search = LookaheadSearch(skills, models, config, torch.Generator().manual_seed(0), success)
    tree = search.plan(*start_state())
    assert tree.depth.max() == (1 if reached else 3)
    assert len(tree.path) == (1 if reached else 3)
    with pytest.raises(ValueError, match="goal_leaves needs"):
        LookaheadSearch(skills, models, config, torch.Generator())


def test_held_means_fingers_closed_on_a_near_object():
    """In hand with the block off-centre (up to 3.4 cm from the grip site) is held; open
    fingers around the object (the grasp scene's start) are not."""
    from workbench.envs import make_env
    from workbench.search.lookahead import holds_object

    in_hand = make_env("workbench/PutAInsideB-v0", in_hand_probability=1.0)
    held = []
    for seed in range(10):
        obs = in_hand.reset(seed=seed)[0]["observation"]
        held.append(obs)
    around = [
        task_env("workbench/Grasp-v0", seed=s)._observation()["observation"] for s in range(5)
    ]
    assert holds_object(torch.as_tensor(np.array(held))).all()
    assert not holds_object(torch.as_tensor(np.array(around))).any()


def lookahead_explorer(
    eps: float,
    refit: dict | None = None,
    commit: int | None = None,
    handover: str = "per_step",
    call_steps: str = "skill_acted",
) -> tuple[LookaheadExplorer, object]:
    search, _ = make_search(accept_all=True, max_height=2)
    env = task_env(seed=4)
    rng = np.random.default_rng(0)
    noise = ActionNoiseExplorer(NoiseConfig(), 4, rng)
    config = LookaheadConfig(
        eps_start=eps,
        eps_end=eps,
        refit=refit,
        commit=commit,
        handover=handover,
        call_steps=call_steps,
    )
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
    assert metrics["explore/random_rate"] == 0.0, "the noise drew actions no env executed"
    assert metrics["explore/plans"] >= 2 and metrics["explore/tree_nodes"] == 4 + 16
    assert "explore/model_error_object_m" in metrics
    finished = sum(v for k, v in metrics.items() if k.startswith("explore/calls/"))
    assert finished >= 1 and all(
        0.0 <= v <= 1.0 for k, v in metrics.items() if k.startswith("explore/call_reached/")
    )
    explorer.start_episodes(np.array([0]))
    assert not explorer.running


def test_committed_skill_runs_exactly_its_steps_whatever_its_termination_says():
    """The authors' commit_for: 3 steps, then a new plan, even where the skill's own
    termination (here forced true at every step) would have stopped it at once."""
    explorer, env = lookahead_explorer(eps=1.0, commit=3)
    for skill in explorer.search.skills:
        skill.terminated = lambda *args: np.array(True)
    obs = env._observation()
    runs = []
    for _ in range(7):
        batch = {k: v[None] for k, v in obs.items()}
        action = explorer.act(batch, policy, 0.0)
        runs.append(id(explorer.running[0]))
        obs = env.step(action[0])[0]
    assert [runs.index(r) for r in runs] == [0, 0, 0, 3, 3, 3, 6]


@pytest.mark.parametrize(
    ("eps", "handover", "low", "high"),
    [(0.5, "per_step", 0.4, 0.6), (1.0, "per_step", 1.0, 1.0), (0.5, "per_call", 1.0, 1.0)],
)
def test_the_hand_over_draws_eps_at_every_step_or_once_per_call(eps, handover, low, high):
    """Algorithm 1's hand-over: a skill whose call never ends (commit) acts on the steps whose
    eps draw wins, about half of them at eps 0.5, the policy on the others, in one call; at
    eps 1 it acts on all of them. Per call, the skill once chosen acts on every step."""
    explorer, env = lookahead_explorer(eps=eps, commit=10_000, handover=handover)
    obs, labels, calls = env._observation(), [], set()
    for _ in range(200):
        batch = {k: v[None] for k, v in obs.items()}
        action = explorer.act(batch, policy, 0.0)
        labels.append(explorer.labels()[0])
        if 0 in explorer.running:
            calls.add(id(explorer.running[0]))
        obs = env.step(action[0])[0]
    started = next(t for t, label in enumerate(labels) if label != POLICY)
    skill_steps = [label != POLICY for label in labels[started:]]
    assert low <= np.mean(skill_steps) <= high and len(calls) == 1
    fraction = explorer.metrics()["explore/skill_step_fraction"]
    assert fraction == pytest.approx(sum(skill_steps) / 200)


def test_a_committed_call_counts_the_steps_its_skill_acted():
    """At eps 0.5 a call of commit 3 ends once its skill has acted 3 times (the authors'
    num_skill_steps), however many policy steps came between."""
    explorer, env = lookahead_explorer(eps=0.5, commit=3)
    obs, calls, acted = env._observation(), [], []
    for _ in range(120):
        batch = {k: v[None] for k, v in obs.items()}
        action = explorer.act(batch, policy, 0.0)
        if explorer.labels()[0] != POLICY:
            if not calls or calls[-1] is not explorer.running[0]:
                calls.append(explorer.running[0])  # kept alive: no id is reused
                acted.append(0)
            acted[-1] += 1
        obs = env.step(action[0])[0]
    finished = acted[:-1]  # the last call may still run
    assert len(finished) >= 5 and set(finished) == {3}


def test_a_call_counting_since_its_start_ends_that_many_env_steps_after_it_began():
    """``call_steps=since_start``: at eps 0.5 a call of commit 3 lives 3 env steps, whoever
    acted on them, its skill on at most 3 (so late in training a new search replans
    from the present state, where the authors' count keeps a call alive for many steps)."""
    explorer, env = lookahead_explorer(eps=0.5, commit=3, call_steps="since_start")
    obs, calls, lived, acted = env._observation(), [], [], []
    for _ in range(120):
        batch = {k: v[None] for k, v in obs.items()}
        action = explorer.act(batch, policy, 0.0)
        running = explorer.running.get(0)
        if running is not None:
            if not calls or calls[-1] is not running:
                calls.append(running)  # kept alive: no id is reused
                lived.append(0)
                acted.append(0)
            lived[-1] += 1
            acted[-1] += explorer.labels()[0] != POLICY
        obs = env.step(action[0])[0]
    assert len(lived) >= 6 and set(lived[:-1]) == {3}, lived
    assert max(acted) <= 3 and min(acted) >= 1, "a call begins on a step its skill acts"


def test_herlase_refits_a_skills_models_on_its_executed_calls_and_resumes_them():
    """Every finished call (sub-goal reached or step limit) is recorded with its start,
    sub-goal and outcome; every ``every_calls`` of a skill its T and u take Adam steps on them;
    the explorer's state carries the refitted models and the records."""
    explorer, env = lookahead_explorer(eps=1.0, refit={"every_calls": 2, "steps": 3})
    before = [copy.deepcopy(m.state_dict()) for m in explorer.search.models]
    obs = env._observation()
    for _ in range(120):
        batch = {k: v[None] for k, v in obs.items()}
        obs = env.step(explorer.act(batch, policy, 0.0)[0])[0]
    recorded = [len(calls["success"]) for calls in explorer.calls]
    assert sum(recorded) >= 2
    refits = explorer.metrics()["explore/refits"]
    assert refits == sum(n // 2 for n in recorded) and refits >= 1
    changed = [
        not all(torch.equal(before[i][k], v) for k, v in model.state_dict().items())
        for i, model in enumerate(explorer.search.models)
    ]
    assert changed == [n >= 2 for n in recorded]
    for calls in explorer.calls:
        starts, finals = np.asarray(calls["start"]), np.asarray(calls["final"])
        assert starts.shape[1:] == finals.shape[1:] == (25,)
    state = explorer.state_dict()
    restored, _ = lookahead_explorer(eps=1.0, refit={"every_calls": 2, "steps": 3})
    restored.load_state_dict(state)
    for model, other in zip(explorer.search.models, restored.search.models, strict=True):
        for key, value in model.state_dict().items():
            assert torch.equal(value, other.state_dict()[key]), key
    assert restored.calls_since_refit == explorer.calls_since_refit
    assert [len(c["success"]) for c in restored.calls] == recorded


def test_refined_successor_model_corrects_itself_on_new_outcomes():
    from workbench.models.fit import refine_skill_model

    records = synthetic_records(512)
    model = SkillModel(25, 3, SkillModelConfig(successor_hidden=[32], success_hidden=[8]))
    states, goals = torch.as_tensor(records["start"]), torch.as_tensor(records["subgoal"])

    def error() -> float:
        predicted, _ = model.predict(states, goals)
        return float((predicted - torch.as_tensor(records["final"])).square().mean())

    untrained = error()
    refine_skill_model(model, records, 300, 64, 3e-3, np.random.default_rng(0))
    assert error() < 0.3 * untrained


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


# ---- a toy scene with analytic skill dynamics --------------------------------------------


class ToySpec:
    """Sub-goals are the task's goal itself: a skill's hop lands exactly where it aims."""

    def __init__(self, name: str) -> None:
        self.name = name

    def sample_goals(self, states, task_goals, mode, generator):
        return task_goals.clone()


class ToySkill:
    """``move_x`` and ``move_y`` move the object along one axis to the sub-goal, ``move_xy``
    along both at once; the critic's edge value is a constant per skill."""

    def __init__(self, name: str, q: float) -> None:
        self.name, self.spec, self.edge_value = name, ToySpec(name), q

    def q_value(self, states, subgoals):
        return torch.full((len(states),), self.edge_value)


class ToyModel:
    def __init__(self, axes: list[int]) -> None:
        self.axes = axes

    def success_probability(self, states, subgoals):
        return torch.ones(len(states))

    def final_states(self, states, subgoals):
        finals = states.clone()
        for axis in self.axes:
            finals[:, 3 + axis] = subgoals[:, axis]
        return finals


def toy_search(value_weight: float, **overrides) -> LookaheadSearch:
    skills = [ToySkill("move_x", -1.0), ToySkill("move_y", -3.0), ToySkill("move_xy", -10.0)]
    models = [ToyModel([0]), ToyModel([1]), ToyModel([0, 1])]
    config = SearchConfig(branching_factor=6, max_height=2, value_weight=value_weight, **overrides)
    return LookaheadSearch(skills, models, config, torch.Generator().manual_seed(1))


TOY_STATE = np.zeros(25, np.float32)
TOY_GOAL = np.array([1.0, 2.0, 0.0], np.float32)


def test_toy_search_finds_the_optimal_two_hop_plan():
    """With edge values, move_x then move_y (or y then x) reaches the goal at cost -4, better
    than any path using move_xy (-10); the two hops land on the goal."""
    tree = toy_search(value_weight=1.0).plan(TOY_STATE, TOY_GOAL)
    assert sorted(tree.skill_names[s] for s in tree.skill[tree.path]) == ["move_x", "move_y"]
    np.testing.assert_allclose(tree.state[tree.path[-1], 3:6], TOY_GOAL)
    assert tree.utility[tree.path[-1]] == pytest.approx(-4.0)


def test_toy_utility_weightings():
    """Without edge values (the authors' code) utility is -distance alone: every leaf at the
    goal ties at 0, so the best leaf is the first such; with final_weight 0 only Q counts."""
    tree = toy_search(value_weight=0.0).plan(TOY_STATE, TOY_GOAL)
    leaves = np.flatnonzero(~np.isnan(tree.utility))
    distance = np.linalg.norm(tree.state[leaves, 3:6] - TOY_GOAL, axis=1)
    np.testing.assert_allclose(tree.utility[leaves], -distance, atol=1e-6)
    assert tree.utility[tree.path[-1]] == pytest.approx(0.0)
    tree = toy_search(value_weight=1.0, final_weight=0.0).plan(TOY_STATE, TOY_GOAL)
    assert [tree.skill_names[s] for s in tree.skill[tree.path]] == ["move_x", "move_x"]


def reference_plan(search: LookaheadSearch, sampled: SearchTree, goal: np.ndarray) -> dict:
    """Algorithm 2 node by node, a plain recursive loop, fed the batched search's random draws
    (each node's skill and sub-goal): predicted states, u, Q, pruning, values and the best leaf."""
    cfg = search.config
    out = {"state": {0: sampled.state[0]}, "value": {0: 0.0}, "pruned": {}, "leaf_utility": {}}
    children = {i: [] for i in range(len(sampled))}
    for node in range(1, len(sampled)):
        children[int(sampled.parent[node])].append(node)

    def expand(node: int) -> None:
        kept_children = []
        for child in children[node]:
            k = int(sampled.skill[child])
            state = torch.as_tensor(out["state"][node])[None]
            goal_k = torch.as_tensor(sampled.subgoal[child])[None]
            u = search.models[k].success_probability(state, goal_k)
            out["pruned"][child] = bool(u[0] <= cfg.success_threshold)
            if out["pruned"][child]:  # T and Q are not asked about a pruned child
                out["state"][child] = np.full_like(out["state"][node], np.nan)
                out["value"][child] = np.nan
            else:
                final = search.models[k].final_states(state, goal_k)
                q = float(search.skills[k].q_value(state, goal_k)[0])
                out["state"][child] = final[0].numpy()
                out["value"][child] = out["value"][node] + cfg.value_weight * q
            if not out["pruned"][child]:
                kept_children.append(child)
                expand(child)
        if node and not kept_children:
            reached = out["state"][node][3:6]
            distance = float(np.linalg.norm(reached - goal))
            out["leaf_utility"][node] = out["value"][node] - cfg.final_weight * distance

    expand(0)
    return out


@pytest.mark.parametrize("value_weight", [0.0, 1.0])
def test_batched_search_equals_the_node_by_node_reference(value_weight):
    search, _ = make_search(value_weight=value_weight, branching_factor=3, max_height=3)
    state, goal = start_state()
    tree = search.plan(state, goal)
    reference = reference_plan(search, tree, goal)
    for node in range(1, len(tree)):
        np.testing.assert_allclose(tree.state[node], reference["state"][node], atol=1e-6)
        assert tree.value[node] == pytest.approx(reference["value"][node], abs=1e-5, nan_ok=True)
        assert tree.pruned[node] == reference["pruned"][node]
    leaves = reference["leaf_utility"]
    assert set(np.flatnonzero(~np.isnan(tree.utility))) == set(leaves)
    for node, utility in leaves.items():
        assert tree.utility[node] == pytest.approx(utility, abs=1e-5)
    assert tree.path[-1] == max(leaves, key=leaves.get)


def test_bench_search_reports_each_branching_factor():
    """Every figure of each branching factor, each consistent with the others."""
    from workbench.search_timing import bench_search
    from workbench.skills.loaded import SkillLibrary

    small = SkillModelConfig(successor_hidden=[8], success_hidden=[8])
    library = SkillLibrary(
        {name: untrained_skill(name) for name in NAMES},
        {name: SkillModel(25, 3, small) for name in NAMES},
    )
    report = bench_search(
        library, "workbench/PickAndMove-v0", [2, 3], SearchConfig(max_height=2), episodes=1
    )
    assert set(report["branching"]) == {"2", "3"} and report["paper"][15] == 286
    for row in report["branching"].values():
        assert row["searches_per_episode"] >= 1
        assert (
            0 < row["nodes_per_search"] <= row["branching_factor"] * (1 + row["branching_factor"])
        )
        assert row["episode_ratio"] > 0 and row["seconds_per_episode"] > 0
        nodes = row["nodes_per_search"] * row["searches_per_episode"]
        assert row["nodes_per_second"] == pytest.approx(nodes / row["seconds_per_episode"])
        assert row["episode_ratio"] == pytest.approx(
            row["episode_seconds"] / row["epsilon_greedy_episode_seconds"]
        )


def tiny_herlase_run(epochs: int, lookahead: dict | None = None):
    """A HERLASE run of 2 episodes per epoch over untrained skills and accepting models; its
    in-memory context."""
    from workbench.methods import train
    from workbench.rl.config import TrainConfig
    from workbench.rl.memory_context import InMemoryContext
    from workbench.run_config import TaskRunConfig
    from workbench.skills.loaded import SkillLibrary

    library = SkillLibrary(
        {name: untrained_skill(name) for name in NAMES},
        {name: ScriptedModel(accept_all=True) for name in NAMES},
    )
    run = TaskRunConfig(
        env="workbench/PickAndMove-v0",
        method="herlase",
        train=TrainConfig(
            epochs=epochs, episodes_per_epoch=2, cycles=2, updates_per_cycle=2, eval_episodes=2
        ),
        lookahead=lookahead,
    )
    ctx = InMemoryContext()
    train(run, ctx, library)
    return ctx


def test_herlase_training_records_rollouts_with_labels_and_trees():
    from workbench.rl.rollouts import trees_of

    ctx = tiny_herlase_run(epochs=1)
    record = ctx.arrays["rollouts/epoch0001_train.npz"]
    n_bodies = task_env().arm.model.nbody
    assert record["poses"].shape == (51, n_bodies, 7) and record["actions"].shape == (50, 4)
    assert set(record["labels"]) <= {"policy", *NAMES} and set(record["labels"]) & set(NAMES)
    trees = trees_of({k: v for k, v in record.items()})
    assert trees and all(0 <= step < 50 for step, _ in trees)
    first_step, first_tree = trees[0]
    assert record["labels"][first_step] == NAMES[first_tree["skill"][first_tree["path"][0]]]
    test_record = ctx.arrays["rollouts/epoch0001_test.npz"]
    assert set(test_record["labels"]) == {"policy"} and test_record["poses"].shape[0] == 51


def test_imitation_clones_skill_steps_into_the_task_policy():
    """With lookahead.imitation, a HERLASE run's updates carry a cloning term on the steps its
    skills executed (logged as train/bc_loss); without the Q-filter every such step is kept."""
    ctx = tiny_herlase_run(epochs=2, lookahead={"imitation": {"q_filter": False, "batch_size": 16}})
    metrics = ctx.metrics[2]  # the first epoch's updates ran before any episode was stored
    assert metrics["train/bc_loss"] > 0 and metrics["train/bc_kept_fraction"] == 1.0
    assert ctx.checkpoint["buffer"]["marked"].any()


def test_cloning_pulls_the_actor_to_demonstrated_actions_where_the_critic_prefers_them():
    from workbench.methods.herlase.cloning import cloning_loss
    from workbench.rl.config import DDPGConfig, NetworkConfig
    from workbench.rl.ddpg import DDPGAgent
    from workbench.rl.her_buffer import Batch

    torch.manual_seed(0)
    agent = DDPGAgent(4, 3, 2, NetworkConfig(), DDPGConfig(actor_lr=1e-2))
    rng = np.random.default_rng(0)
    demo = Batch(
        obs=rng.normal(size=(64, 4)).astype(np.float32),
        goal=rng.normal(size=(64, 3)).astype(np.float32),
        action=np.full((64, 2), 0.7, np.float32),
        reward=np.zeros(64, np.float32),
        next_obs=rng.normal(size=(64, 4)).astype(np.float32),
    )
    filtered = DDPGAgent(4, 3, 2, NetworkConfig(), DDPGConfig())
    # a critic that rates every action by -|a + 0.7|: the demonstrated 0.7 always loses to
    # the untrained actor's actions near 0, so the filter keeps none of them
    filtered.critic.forward = lambda inputs, actions, frozen=False: -(actions + 0.7).abs().sum(-1)
    assert cloning_loss(filtered, demo, q_filter=True)[1] == 0.0
    assert cloning_loss(filtered, demo, q_filter=False)[1] == 1.0

    before = np.abs(agent.act(demo.obs, demo.goal) - 0.7).mean()
    for _ in range(50):  # HERLASE's term as the step trainer hands it to the update
        agent.update(demo, lambda a: (10.0 * cloning_loss(a, demo, q_filter=False)[0], {}))
    after = np.abs(agent.act(demo.obs, demo.goal) - 0.7).mean()
    assert after < 0.3 * before


@pytest.mark.parametrize(
    "device, message",
    [("tpu", "'tpu' is not a device (allowed: cpu, cuda, cuda:N)"), ("cuda:x", "not a device")],
)
def test_a_search_device_that_is_no_device_is_refused(device, message):
    from workbench.config import validate
    from workbench.errors import WorkbenchInputError

    with pytest.raises(WorkbenchInputError, match="device") as error:
        validate(SearchConfig, {"device": device})
    assert message in str(error.value) and "\n" not in str(error.value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is here")
def test_cuda_is_refused_where_torch_sees_no_cuda_device():
    from workbench.config import validate
    from workbench.errors import WorkbenchInputError

    with pytest.raises(WorkbenchInputError, match="torch sees no CUDA device here"):
        validate(SearchConfig, {"device": "cuda"})


def test_the_search_device_is_not_part_of_a_runs_identity(monkeypatch):
    from workbench.methods.herlase.config import LookaheadConfig
    from workbench.pipeline.profile import task_run_stage
    from workbench.run_config import TaskRunConfig

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)

    def identity(device: str) -> str:
        search = SearchConfig(device=device)
        run = TaskRunConfig(
            env="workbench/PickAndMove-v0",
            method="herlase",
            lookahead=LookaheadConfig(search=search),
        )
        assert run.lookahead.search.device == device
        return task_run_stage(run).identity({"skills": "x"})

    assert identity("cpu") == identity("cuda") == identity("cuda:1")


def fitted_like_search(device: str) -> LookaheadSearch:
    """A search over untrained skills and small untrained models (no test doubles), so that
    every network it calls can move to a device."""
    torch.manual_seed(0)
    small = SkillModelConfig(successor_hidden=[16], success_hidden=[8])
    models = [SkillModel(25, 3, small) for _ in NAMES]
    skills = [untrained_skill(name, seed) for seed, name in enumerate(NAMES)]
    config = SearchConfig(branching_factor=4, max_height=2, success_threshold=0.0, device=device)
    return LookaheadSearch(skills, models, config, torch.Generator().manual_seed(0))


@pytest.mark.services
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_the_search_on_cuda_draws_the_same_tree_as_on_the_cpu_and_follows_refits():
    state, goal = start_state()
    on_cpu, on_cuda = fitted_like_search("cpu"), fitted_like_search("cuda")
    cpu_tree, cuda_tree = on_cpu.plan(state, goal), on_cuda.plan(state, goal)
    np.testing.assert_array_equal(cpu_tree.skill, cuda_tree.skill)
    np.testing.assert_array_equal(cpu_tree.parent, cuda_tree.parent)
    np.testing.assert_allclose(cpu_tree.subgoal, cuda_tree.subgoal, atol=1e-5)
    for field in ("success_prob", "state", "q"):
        np.testing.assert_allclose(
            getattr(cpu_tree, field), getattr(cuda_tree, field), atol=1e-4, err_msg=field
        )
    # a model changed in place on the CPU (as refitting does) reaches the device's copy
    for search in (on_cpu, on_cuda):
        with torch.no_grad():
            search.models[0].successor[-1].bias.add_(0.5)
        search.refresh_model(0)
    s = torch.as_tensor(state)[None]
    g = torch.zeros(1, 3)
    np.testing.assert_allclose(
        on_cpu.networks.final_states(0, s, g), on_cuda.networks.final_states(0, s, g), atol=1e-4
    )

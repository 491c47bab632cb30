"""The manipulation suite: goal-env contract, determinism, exact state, solvability."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from workbench.envs import make_env
from workbench.envs.phases import episode_phases
from workbench.envs.registry import TASK_ENVS, WORKBENCH_ENVS
from workbench.envs.scene import Container, SceneSpec
from workbench.envs.scripted import ScriptedController
from workbench.envs.tasks import TASKS, make_task
from workbench.errors import WorkbenchInputError

ENV_IDS = list(WORKBENCH_ENVS)


def scripted_episode(env, controller, seed: int) -> tuple[list, float]:
    obs, _ = env.reset(seed=seed)
    record = []
    info = {"is_success": 0.0}
    for _ in range(env.spec.max_episode_steps):
        action = controller(obs)
        next_obs, reward, _, _, info = env.step(action)
        record.append((obs, action, reward, next_obs, info))
        obs = next_obs
    return record, info["is_success"]


def controller_for(env_id: str, env):
    return env.unwrapped.task.scripted_controller()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_env_checker_passes(env_id):
    check_env(make_env(env_id).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_compute_reward_agrees_with_step_also_batched(env_id):
    env = make_env(env_id)
    record, _ = scripted_episode(env, controller_for(env_id, env), seed=3)
    achieved = np.stack([step[3]["achieved_goal"] for step in record])
    desired = np.stack([step[3]["desired_goal"] for step in record])
    rewards = np.array([step[2] for step in record])
    infos = [step[4] for step in record]
    keys = env.unwrapped.reward_info_keys
    info_arrays = {k: np.array([i[k] for i in infos]) for k in keys}
    assert np.array_equal(env.unwrapped.compute_reward(achieved, desired, info_arrays), rewards)
    assert np.array_equal(env.unwrapped.compute_reward(achieved, desired, infos), rewards)
    half = len(rewards) // 2 * 2
    shaped = env.unwrapped.compute_reward(
        achieved[:half].reshape(2, -1, 3),
        desired[:half].reshape(2, -1, 3),
        {k: v[:half].reshape(2, -1) for k, v in info_arrays.items()},
    )
    assert np.array_equal(shaped, rewards[:half].reshape(2, -1))
    for _, _, reward, next_obs, info in record[:5]:
        one = env.unwrapped.compute_reward(
            next_obs["achieved_goal"], next_obs["desired_goal"], info
        )
        assert float(one) == reward


@pytest.mark.parametrize("env_id", ["workbench/PickAndMove-v0", "workbench/StackAOnB-v0"])
def test_same_seed_same_trajectory(env_id):
    def rollout():
        env = make_env(env_id)
        env.reset(seed=11)
        env.action_space.seed(11)
        return [env.step(env.action_space.sample())[0]["observation"] for _ in range(15)]

    first, second = rollout(), rollout()
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))


@pytest.mark.parametrize("env_id", ["workbench/PutAInsideB-v0", "workbench/Transit-v0"])
def test_get_and_set_state_replay_bit_for_bit(env_id):
    env = make_env(env_id)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(env.action_space.sample())
    state = env.unwrapped.get_state()
    actions = rng.uniform(-1, 1, (10, env.action_space.shape[0])).astype(np.float32)
    first = [env.step(a)[0] for a in actions]
    poses_first = env.unwrapped.poses()
    env.reset(seed=99)  # somewhere else entirely
    env.unwrapped.set_state(state)
    second = [env.step(a)[0] for a in actions]
    for a, b in zip(first, second, strict=True):
        for key in a:
            assert np.array_equal(a[key], b[key]), key
    assert np.array_equal(poses_first, env.unwrapped.poses())


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_scripted_controller_solves_every_task(env_id):
    env = make_env(env_id, variant="test")
    controller = controller_for(env_id, env)
    successes = [scripted_episode(env, controller, seed)[1] for seed in range(6)]
    assert np.mean(successes) >= 5 / 6, successes


def test_an_episode_solved_before_its_end_is_solved_once_not_at_the_last_step():
    """The paper's episode ends at its first success (``solved_once``); the workbench's test
    reads the last step (``solved``)."""
    obs, _ = make_env("workbench/PickAndMove-v0").reset(seed=0)
    observations = np.tile(obs["observation"], (3, 4, 1))  # 3 episodes of 3 steps
    solved = np.array([[False, True, False], [False, False, True], [False, False, False]])
    phases = episode_phases(observations, solved)
    assert list(phases["solved_once"]) == [True, True, False]
    assert list(phases["solved"]) == [False, True, False]


def test_high_wall_blocks_the_straight_path_and_not_the_detour():
    env = make_env("workbench/PutAInsideBHighWall-v0", variant="test")
    straight = [scripted_episode(env, ScriptedController(), s)[1] for s in range(4)]
    detour = [
        scripted_episode(env, controller_for("workbench/PutAInsideBHighWall-v0", env), s)[1]
        for s in range(4)
    ]
    assert sum(straight) == 0
    assert sum(detour) >= 3


def test_stacking_needs_contact_with_b():
    env = make_env("workbench/StackAOnB-v0")
    goal = np.array([1.3, 0.95, 0.475])  # top of B
    near = goal + [0.0, 0.0, 0.01]
    assert env.unwrapped.compute_reward(near, goal, {"touching_b": 1.0}) == 0.0
    assert env.unwrapped.compute_reward(near, goal, {"touching_b": 0.0}) == -1.0
    distance_alone = make_env("workbench/StackAOnB-v0", contact=False)
    assert distance_alone.unwrapped.compute_reward(near, goal, {"touching_b": 0.0}) == 0.0
    assert distance_alone.unwrapped.compute_reward(near + 0.05, goal, {"touching_b": 1.0}) == -1.0


def test_a_hindsight_goal_off_b_asks_the_touch_only_under_hindsight_contact():
    """A batch as HER rescores it: B's top (the env's goal) and a point off B, each met with
    and without the touch."""
    top, off_b = np.array([1.3, 0.95, 0.475]), np.array([1.2, 0.7, 0.45])
    goals = np.array([top, top, off_b, off_b])
    achieved = goals + [0.0, 0.0, 0.01]
    info = {"touching_b": np.array([1.0, 0.0, 1.0, 0.0])}
    as_written = make_env("workbench/StackAOnB-v0").unwrapped
    assert list(as_written.compute_reward(achieved, goals, info)) == [0.0, -1.0, 0.0, -1.0]
    on_b_alone = make_env("workbench/StackAOnB-v0", hindsight_contact=False).unwrapped
    assert list(on_b_alone.compute_reward(achieved, goals, info)) == [0.0, -1.0, 0.0, 0.0]
    assert on_b_alone.compute_reward(achieved[2] + 0.05, off_b, {"touching_b": 0.0}) == -1.0


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: make_task("pour_water"), "unknown task 'pour_water'; allowed: transit"),
        (lambda: Container(wall_height=-0.02), "wall_height must be > 0 (above the table)"),
        (
            lambda: make_task("stack_a_on_b", contact="no"),
            "contact must be true or false, got 'no'",
        ),
        (
            lambda: make_task("stack_a_on_b", hindsight_contact=1),
            "hindsight_contact must be true or false, got 1",
        ),
        (lambda: make_task("pick_and_move", distance_threshold=-0.01), "distance_threshold"),
        (lambda: make_task("put_a_inside_b", xy_threshold=0.0), "xy_threshold must be a finite"),
        (lambda: make_task("pick_and_move", min_separation=10), "min_separation must be in"),
        (lambda: make_task("pick_and_move", in_hand_probability=1.5), "in_hand_probability"),
        (lambda: make_task("grasp", lift_range=(0.1, 0.02)), "lift_range"),
        (lambda: SceneSpec(object_half_size=0.2), "object_half_size must be in"),
        (lambda: Container(wall_height=0.03, high_wall_height=0.01), "high_wall_height"),
        (lambda: make_task("transit", colour="red"), "unexpected keyword argument 'colour'"),
    ],
)
def test_bad_constructor_arguments_name_the_argument(make, message):
    with pytest.raises(WorkbenchInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make()


def test_gymnasium_vector_api_steps_the_scenes_together():
    import gymnasium as gym

    envs = gym.make_vec("workbench/PickAndMove-v0", num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=0)
    assert obs["observation"].shape == (2, 25) and obs["desired_goal"].shape == (2, 3)
    obs, reward, _, _, _ = envs.step(envs.action_space.sample())
    assert reward.shape == (2,) and set(np.unique(reward)) <= {-1.0, 0.0}
    assert obs["observation"][0].tolist() != obs["observation"][1].tolist()
    envs.close()


def test_env_kwargs_reach_training_envs_and_the_test_variant_keeps_its_own():
    from workbench.rl.vec_env import LockstepGoalEnvs

    def holding(obs: np.ndarray) -> bool:  # object at the grip site, fingers closed on it
        return bool(np.linalg.norm(obs[6:9]) < 0.04 and obs[9:11].sum() < 0.07)

    in_hand = {"in_hand_probability": 1.0}
    train = LockstepGoalEnvs("workbench/PickAndMove-v0", 2, seed=0, env_kwargs=in_hand)
    assert all(holding(obs) for _ in range(5) for obs in train.reset()["observation"])
    test = LockstepGoalEnvs(
        "workbench/PutAInsideB-v0", 2, seed=0, variant="test", env_kwargs=in_hand
    )
    assert not any(holding(obs) for _ in range(5) for obs in test.reset()["observation"])
    train.close()
    test.close()


@pytest.mark.parametrize("env_id", list(WORKBENCH_ENVS))
def test_stable_baselines3_check_env_passes(env_id):
    """SB3's checker passes its object array of info dicts to compute_reward, among others."""
    env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make_env(env_id)
    env_checker.check_env(env.unwrapped, warn=False)
    env.close()


def test_gym_make_registers_the_ids_through_the_module_prefix():
    """As gymnasium 1.x does for plugins: 'module:id' imports the module, which registers."""
    import subprocess
    import sys

    code = "import gymnasium as gym; gym.make('workbench.envs:workbench/PickAndMove-v0').reset()"
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


@pytest.mark.parametrize("name", list(TASKS))
def test_a_task_class_is_its_own_registration(name):
    """Id, time limit, kind and test variant come from the task class alone."""
    task = TASKS[name]
    spec = gym.spec(task.env_id)
    assert spec.max_episode_steps == task.episode_steps
    assert spec.kwargs == {"task": name}
    assert (task.env_id in TASK_ENVS) != task.skill_scene
    made = make_env(task.env_id, variant="test").unwrapped.task
    assert isinstance(made, task)
    for key, value in task.test_variant.items():
        assert getattr(made, key) == value

"""HER relabelling: where relabelled goals come from, and their rewards."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.envs import make_env
from workbench.rl.her_buffer import HerReplayBuffer

HORIZON = 10


def fetch_reward(achieved, goal, info):
    return make_env("FetchReach-v4").unwrapped.compute_reward(achieved, goal, info)


def buffer_with_tagged_episodes(strategy: str, replay_k: int = 4, reward_fn=None):
    """Achieved goals encode (episode, step) so a sampled goal says where it came from."""
    episodes = 6
    buffer = HerReplayBuffer(16, HORIZON, 2, 3, 1, reward_fn or fetch_reward, strategy, replay_k)
    achieved = np.zeros((episodes, HORIZON + 1, 3), np.float32)
    achieved[..., 0] = np.arange(episodes)[:, None]
    achieved[..., 1] = np.arange(HORIZON + 1)[None, :]
    obs = np.zeros((episodes, HORIZON + 1, 2), np.float32)
    obs[..., 0] = np.arange(episodes)[:, None]
    obs[..., 1] = np.arange(HORIZON + 1)[None, :]
    goal = np.full((episodes, HORIZON, 3), -7.0, np.float32)  # original goals: never achieved
    action = np.zeros((episodes, HORIZON, 1), np.float32)
    buffer.add_episodes(obs, achieved, goal, action)
    return buffer


def test_future_goals_come_from_the_same_episode_and_a_later_step():
    buffer = buffer_with_tagged_episodes("future")
    batch = buffer.sample(4000, np.random.default_rng(0))
    relabelled = batch.goal[:, 0] != -7.0
    assert relabelled.mean() == pytest.approx(0.8, abs=0.03), "replay_k=4 relabels 4 in 5"
    episode, step = batch.obs[relabelled, 0], batch.obs[relabelled, 1]
    goal_episode, goal_step = batch.goal[relabelled, 0], batch.goal[relabelled, 1]
    assert np.array_equal(goal_episode, episode)
    assert np.all(goal_step > step) and np.all(goal_step <= HORIZON)
    assert set(np.unique(goal_step - step)) >= {1, HORIZON - 1}, "every later step can be drawn"
    assert np.array_equal(batch.next_obs[:, 1], batch.obs[:, 1] + 1)


def test_final_goals_are_the_last_achieved_goal():
    buffer = buffer_with_tagged_episodes("final", replay_k=1)
    batch = buffer.sample(2000, np.random.default_rng(1))
    relabelled = batch.goal[:, 0] != -7.0
    assert relabelled.mean() == pytest.approx(0.5, abs=0.04)
    assert np.all(batch.goal[relabelled, 1] == HORIZON)
    assert np.array_equal(batch.goal[relabelled, 0], batch.obs[relabelled, 0])


def test_no_relabelling_keeps_the_desired_goals():
    batch = buffer_with_tagged_episodes("none").sample(500, np.random.default_rng(2))
    assert np.all(batch.goal == -7.0)


def test_rewards_equal_compute_reward_of_the_next_achieved_goal():
    buffer = buffer_with_tagged_episodes("future")
    batch = buffer.sample(1000, np.random.default_rng(3))
    next_achieved = np.stack(
        [batch.obs[:, 0], batch.obs[:, 1] + 1, np.zeros(len(batch.obs))], axis=1
    )
    expected = fetch_reward(next_achieved, batch.goal, {})
    assert np.array_equal(batch.reward, expected)
    assert set(np.unique(batch.reward)) == {-1.0, 0.0}, "relabelled goals one step ahead succeed"


def test_buffer_overwrites_oldest_episodes_and_round_trips():
    buffer = HerReplayBuffer(4, HORIZON, 2, 3, 1, fetch_reward)
    for value in range(6):
        full = lambda steps, dim, v=value: np.full((1, steps, dim), v, np.float32)  # noqa: E731
        buffer.add_episodes(
            full(HORIZON + 1, 2), full(HORIZON + 1, 3), full(HORIZON, 3), full(HORIZON, 1)
        )
    assert buffer.size == 4
    assert sorted(buffer.obs[:, 0, 0]) == [2, 3, 4, 5]
    copy = HerReplayBuffer(4, HORIZON, 2, 3, 1, fetch_reward)
    copy.load_state_dict(buffer.state_dict())
    assert np.array_equal(copy.obs, buffer.obs) and copy.next_slot == buffer.next_slot


def test_marked_samples_come_from_the_marked_steps_only_and_survive_a_checkpoint():
    buffer = buffer_with_tagged_episodes("future")
    assert buffer.sample_marked(8, np.random.default_rng(0)) is None, "nothing marked yet"
    marked = np.zeros((2, HORIZON), bool)
    marked[0, 3:5] = marked[1, 7] = True
    obs = np.zeros((2, HORIZON + 1, 2), np.float32)
    obs[..., 0] = np.array([10, 11])[:, None]
    obs[..., 1] = np.arange(HORIZON + 1)
    achieved = np.zeros((2, HORIZON + 1, 3), np.float32)
    goal = np.zeros((2, HORIZON, 3), np.float32)
    buffer.add_episodes(obs, achieved, goal, np.zeros((2, HORIZON, 1), np.float32), None, marked)
    restored = HerReplayBuffer(16, HORIZON, 2, 3, 1, fetch_reward, "future", 4)
    restored.load_state_dict(buffer.state_dict())
    batch = restored.sample_marked(600, np.random.default_rng(1))
    drawn = {tuple(pair) for pair in batch.obs.astype(int).tolist()}
    assert drawn == {(10, 3), (10, 4), (11, 7)}


def test_marked_samples_are_relabelled_as_the_replay_batch_is():
    buffer = HerReplayBuffer(4, HORIZON, 2, 3, 1, fetch_reward, "future", 4)
    marked = np.zeros((1, HORIZON), bool)
    marked[0, 2] = True
    achieved = np.zeros((1, HORIZON + 1, 3), np.float32)
    achieved[0, :, 0] = np.arange(HORIZON + 1)  # the achieved goal's x is its step
    goal = np.full((1, HORIZON, 3), -1.0, np.float32)  # the task's goal, never achieved
    obs = np.zeros((1, HORIZON + 1, 2), np.float32)
    buffer.add_episodes(obs, achieved, goal, np.zeros((1, HORIZON, 1), np.float32), None, marked)
    replayed = buffer.sample_marked(400, np.random.default_rng(0)).goal[:, 0]
    assert 0.1 < (replayed == -1).mean() < 0.3, "the task's goal kept with p = 1 / (1 + k)"
    relabelled = replayed[replayed != -1]
    assert relabelled.min() >= 3 and relabelled.max() <= HORIZON, "achieved after the step"

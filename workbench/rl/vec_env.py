"""Several goal envs stepped in lockstep through fixed-length episodes.

HER stores whole episodes, so all envs start and end their episodes together; that keeps the
rollout arrays rectangular and the epoch boundaries on episode boundaries (which makes a resumed
run continue exactly as an uninterrupted one).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from workbench.envs.registry import make_env


class LockstepGoalEnvs:
    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int,
        horizon: int | None = None,
        variant: str = "train",
    ) -> None:
        kwargs = {"max_episode_steps": horizon} if horizon else {}
        self.envs: list[gym.Env] = [
            make_env(env_id, variant=variant, **kwargs) for _ in range(n_envs)
        ]
        self.info_keys: tuple[str, ...] = tuple(
            getattr(self.envs[0].unwrapped, "reward_info_keys", ())
        )
        for index, env in enumerate(self.envs):
            env.reset(seed=seed + index)  # creates each env's generator from the run's seed
            env.action_space.seed(seed + index)
        self.horizon = int(horizon or self.envs[0].spec.max_episode_steps)
        space = self.envs[0].observation_space
        self.obs_dim = space["observation"].shape[0]
        self.goal_dim = space["desired_goal"].shape[0]
        self.action_dim = self.envs[0].action_space.shape[0]

    def __len__(self) -> int:
        return len(self.envs)

    def reset(self) -> dict[str, np.ndarray]:
        return _stack([env.reset()[0] for env in self.envs])

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, np.ndarray]]:
        """Observations, the envs' ``is_success`` flags and the reward-info values after one
        step of each env."""
        observations, successes, infos = [], [], []
        for env, action in zip(self.envs, actions, strict=True):
            obs, _, _, _, info = env.step(action)
            observations.append(obs)
            successes.append(float(info.get("is_success", 0.0)))
            infos.append(info)
        reward_info = {k: np.array([i[k] for i in infos], np.float32) for k in self.info_keys}
        return _stack(observations), np.asarray(successes), reward_info

    def compute_reward(
        self, achieved: np.ndarray, goal: np.ndarray, info: dict[str, np.ndarray]
    ) -> np.ndarray:
        return self.envs[0].unwrapped.compute_reward(achieved, goal, info)

    def rng_states(self) -> list[dict]:
        return [env.unwrapped.np_random.bit_generator.state for env in self.envs]

    def set_rng_states(self, states: list[dict]) -> None:
        for env, state in zip(self.envs, states, strict=True):
            env.unwrapped.np_random.bit_generator.state = state

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _stack(observations: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {
        key: np.stack([obs[key] for obs in observations]).astype(np.float32)
        for key in observations[0]
    }

"""HER's exploration: epsilon-uniform random actions, else the policy plus Gaussian noise."""

from __future__ import annotations

import numpy as np

from workbench.explore.base import Policy
from workbench.rl.config import NoiseConfig
from workbench.rl.rollouts import POLICY


class ActionNoiseExplorer:
    def __init__(self, config: NoiseConfig, action_dim: int, rng: np.random.Generator) -> None:
        self.config = config
        self.action_dim = action_dim
        self.rng = rng
        self.random_actions = 0
        self.actions = 0
        self.last_batch = 0

    def start_episodes(self, env_indices: np.ndarray) -> None:
        pass  # holds nothing across steps

    def act(
        self, observations: dict[str, np.ndarray], policy: Policy, progress: float
    ) -> np.ndarray:
        actions = policy(observations["observation"], observations["desired_goal"])
        n = len(actions)
        actions = actions + self.config.noise_std * self.rng.standard_normal(actions.shape)
        actions = np.clip(actions, -1.0, 1.0)
        uniform = self.rng.random(n) < self.config.random_eps
        actions[uniform] = self.rng.uniform(-1.0, 1.0, (int(uniform.sum()), self.action_dim))
        self.random_actions += int(uniform.sum())
        self.actions += n
        self.last_batch = n
        return actions.astype(np.float32)

    def metrics(self) -> dict[str, float]:
        rate = self.random_actions / max(self.actions, 1)
        self.random_actions = self.actions = 0
        return {"explore/rate": rate}

    def labels(self) -> list[str]:
        return [POLICY] * self.last_batch

    def take_trees(self) -> list[tuple[int, object]]:
        return []

    def state_dict(self) -> dict[str, object]:
        return {}

    def load_state_dict(self, state: dict[str, object]) -> None:
        pass

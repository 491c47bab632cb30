"""HER's exploration: epsilon-uniform random actions, else the policy plus Gaussian noise;
with ``noise.grip="policy"`` the gripper command is the policy's own in both."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from workbench.envs.robot import GRIP_ACTION
from workbench.rl.config import NoiseConfig
from workbench.rl.explorer import RANDOM_RATE, Explorer, Policy

if TYPE_CHECKING:
    from workbench.methods.spec import MethodRun
    from workbench.rl.ddpg import DDPGAgent
    from workbench.rl.vec_env import LockstepGoalEnvs


class ActionNoiseExplorer(Explorer):
    def __init__(self, config: NoiseConfig, action_dim: int, rng: np.random.Generator) -> None:
        self.config = config
        self.action_dim = action_dim
        self.rng = rng
        self.random_actions = 0
        self.actions = 0
        self.last_uniform = np.zeros(0, dtype=bool)

    def act(
        self, observations: dict[str, np.ndarray], policy: Policy, progress: float
    ) -> np.ndarray:
        chosen = policy(observations["observation"], observations["desired_goal"])
        n = len(chosen)
        actions = chosen + self.config.noise_std * self.rng.standard_normal(chosen.shape)
        actions = np.clip(actions, -1.0, 1.0)
        uniform = self.rng.random(n) < self.config.random_eps
        actions[uniform] = self.rng.uniform(-1.0, 1.0, (int(uniform.sum()), self.action_dim))
        self.last_uniform = uniform
        if self.config.grip == "policy" and self.action_dim > GRIP_ACTION:
            actions[:, GRIP_ACTION] = chosen[:, GRIP_ACTION]
        self.random_actions += int(uniform.sum())
        self.actions += n
        self.last_batch = n
        return actions.astype(np.float32)

    def replaced(self, env_indices: list[int]) -> None:
        """The last actions of these envs were not executed (a skill acted instead): they
        leave the count of random actions."""
        self.random_actions -= int(self.last_uniform[env_indices].sum())
        self.actions -= len(env_indices)

    def metrics(self) -> dict[str, float]:
        rate = self.random_actions / max(self.actions, 1)
        self.random_actions = self.actions = 0
        return {RANDOM_RATE: rate}


def explorer_for_run(
    run: MethodRun, envs: LockstepGoalEnvs, agent: DDPGAgent, rng: np.random.Generator
) -> ActionNoiseExplorer:
    """HER's explorer of a task run (``METHODS["her"]``)."""
    return ActionNoiseExplorer(run.spec.train.noise, envs.action_dim, rng)

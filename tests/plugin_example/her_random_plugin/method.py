"""``her_random``: DDPG + HER whose exploration is a uniform random action with probability
``random_exploration.probability``, else the policy's action as it is (no Gaussian noise)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from workbench import register_method
from workbench.config import StrictModel
from workbench.methods.spec import MethodRun, Section, step_method
from workbench.rl.explorer import RANDOM_RATE, Explorer, Policy


class RandomExplorationConfig(StrictModel):
    """The method's own config section: ``random_exploration.*`` in a profile or a run."""

    probability: float = Field(
        0.3, ge=0.0, le=1.0, description="chance that an action is uniform in [-1, 1]"
    )


class UniformRandomExplorer(Explorer):
    """The policy's action, replaced by a uniform random one with probability ``probability``."""

    def __init__(self, probability: float, action_dim: int, rng: np.random.Generator) -> None:
        self.probability = probability
        self.action_dim = action_dim
        self.rng = rng
        self.random_actions = self.actions = 0

    def act(
        self, observations: dict[str, np.ndarray], policy: Policy, progress: float
    ) -> np.ndarray:
        actions = np.array(policy(observations["observation"], observations["desired_goal"]))
        uniform = self.rng.random(len(actions)) < self.probability
        actions[uniform] = self.rng.uniform(-1.0, 1.0, (int(uniform.sum()), self.action_dim))
        self.random_actions += int(uniform.sum())
        self.last_batch = len(actions)
        self.actions += self.last_batch
        return actions.astype(np.float32)

    def metrics(self) -> dict[str, float]:
        rate = self.random_actions / max(self.actions, 1)
        self.random_actions = self.actions = 0
        return {RANDOM_RATE: rate}


def explorer_for_run(
    run: MethodRun, envs: Any, agent: Any, rng: np.random.Generator
) -> UniformRandomExplorer:
    """The explorer of one task run, from the run's own section."""
    probability = run.section(RandomExplorationConfig).probability
    return UniformRandomExplorer(probability, envs.action_dim, rng)


def register() -> None:
    """The entry point ``her_random``: one registration."""
    register_method(
        "her_random",
        step_method(
            "HER (uniform random)",
            explorer_for_run,
            sections={"random_exploration": Section(RandomExplorationConfig, "random actions")},
        ),
    )

"""A trained skill: its policy and critic over its own state, acting in a task's action space."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch

from workbench.envs.robot import FINGER_OPEN, ObservationLayout
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.policy_file import load_agent
from workbench.skills.library import SkillSpec, skill_spec

OPEN_FINGERS = 0.9 * FINGER_OPEN  # fingers at least this open are taken as commanded open


class Skill:
    """``spec`` (what the skill is) with ``agent`` (its trained actor, critic and normalisers).

    All methods take task observations (``[n, 25]``) and sub-goals (``[n, 3]``) in batches.
    """

    def __init__(self, spec: SkillSpec, agent: DDPGAgent) -> None:
        self.spec = spec
        self.agent = agent

    @classmethod
    def load(cls, name: str, policy_path: Path) -> Skill:
        agent, payload = load_agent(policy_path)
        spec = skill_spec(name)
        if payload["env"] != spec.env_id:
            raise ValueError(
                f"policy '{policy_path}' was trained on {payload['env']}, not on {name}'s "
                f"scene {spec.env_id}"
            )
        return cls(spec, agent)

    @property
    def name(self) -> str:
        return self.spec.name

    def on(self, device: torch.device) -> Skill:
        """A copy whose networks live on ``device``, for ``q_value`` on tensors there."""
        return Skill(self.spec, copy.deepcopy(self.agent).to(device))

    def act(self, task_obs: np.ndarray, subgoals: np.ndarray) -> np.ndarray:
        """The task's 4-D actions for the skill's deterministic actions."""
        actions = self.agent.act(self.spec.state(task_obs), subgoals)
        if self.spec.controls_gripper:
            return actions
        return np.concatenate([actions, hold_gripper(task_obs)[:, None]], axis=1)

    @torch.inference_mode()
    def q_value(self, task_obs: torch.Tensor, subgoals: torch.Tensor) -> torch.Tensor:
        """Q(s, g, pi(s, g)) of the skill's critic, for the look-ahead search's edge values."""
        inputs = self.agent.inputs(self.spec.state(task_obs), subgoals)
        return self.agent.critic(inputs, self.agent.actor(inputs))

    def reached(self, task_obs: np.ndarray, subgoals: np.ndarray) -> np.ndarray:
        achieved = task_obs[..., self.spec.achieved]
        return np.linalg.norm(achieved - subgoals, axis=-1) < self.spec.threshold

    def terminated(
        self,
        task_obs: np.ndarray,
        subgoals: np.ndarray,
        steps: np.ndarray,
        task_success: np.ndarray,
    ) -> np.ndarray:
        """Whether a running skill stops: its sub-goal reached, its step limit hit, or the
        task's goal reached."""
        return (
            self.reached(task_obs, subgoals)
            | (np.asarray(steps) >= self.spec.step_limit)
            | (np.asarray(task_success) > 0.5)
        )


def hold_gripper(task_obs: np.ndarray) -> np.ndarray:
    """The grip command that keeps the fingers as they are: open stays open, closed (or closed
    on an object) stays closed. The finger servos take an absolute command, so "leave the
    gripper alone" is read off the fingers' opening."""
    opening = np.asarray(task_obs)[..., ObservationLayout.FINGERS].mean(axis=-1)
    return np.where(opening >= OPEN_FINGERS, 1.0, -1.0).astype(np.float32)


def load_skills(names: tuple[str, ...] | list[str], policy_paths: dict[str, Path]) -> list[Skill]:
    return [Skill.load(name, policy_paths[name]) for name in names]

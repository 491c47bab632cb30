"""The paper's three skills as data: scene, state and action abstraction, goal space, termination.

Every task observes the 25-D observation of ``FetchArm.observation`` (``ObservationLayout``); a
skill sees a projection of it (transit: gripper position and velocity; grasp and transfer: all
of it) and is trained on its own scene. Its sub-goal is a 3-D point: the gripper's target for
transit, the object's for grasp and transfer.

Sub-goals are sampled for the look-ahead search and for collecting skill outcomes, batched on
tensors, either ``uniform`` over the skill's goal space or ``state_biased`` as the authors' code
does (transit to near the object, transfer to near the task's goal). Grasp's goal space is the
same in both: straight above the object, at a height in its lift range.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np
import torch

from workbench.envs.robot import ObservationLayout, Workspace
from workbench.envs.tasks import Grasp, Transfer, Transit
from workbench.errors import WorkbenchInputError

GoalSampling = Literal["uniform", "state_biased"]
ArrayOrTensor = TypeVar("ArrayOrTensor", np.ndarray, torch.Tensor)

TRANSIT_BIAS = 0.03  # authors' code: transit sub-goal = object position +- U(0.03)
TRANSFER_BIAS = 0.10  # authors' code: transfer sub-goal = task goal +- U(0.1)


GoalBox = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
BiasedGoals = Callable[[torch.Tensor, torch.Tensor, torch.Generator], torch.Tensor]


def _fixed_box(low: tuple[float, ...], high: tuple[float, ...]) -> GoalBox:
    def box(states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = len(states)
        return torch.tensor(low).float().expand(n, 3), torch.tensor(high).float().expand(n, 3)

    return box


def grasp_box(states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Straight above the object, lifted by the lift range (x and y fixed)."""
    low, high = (
        states[:, ObservationLayout.OBJECT_POS].clone(),
        states[:, ObservationLayout.OBJECT_POS].clone(),
    )
    low[:, 2] += Grasp.lift_range[0]
    high[:, 2] += Grasp.lift_range[1]
    return low, high


def _around(centres: torch.Tensor, spread: float, generator: torch.Generator) -> torch.Tensor:
    return centres + spread * (2 * torch.rand(centres.shape, generator=generator) - 1)


def transit_near_object(
    states: torch.Tensor, task_goals: torch.Tensor, generator: torch.Generator
) -> torch.Tensor:
    """The authors' transit sub-goals: near the object, inside the workspace."""
    workspace = Workspace()
    goals = _around(states[:, ObservationLayout.OBJECT_POS], TRANSIT_BIAS, generator)
    return goals.clamp(torch.tensor(workspace.low), torch.tensor(workspace.high))


def transfer_near_goal(
    states: torch.Tensor, task_goals: torch.Tensor, generator: torch.Generator
) -> torch.Tensor:
    """The authors' transfer sub-goals: near the task's goal."""
    return _around(task_goals, TRANSFER_BIAS, generator)


@dataclass(frozen=True)
class SkillSpec:
    """What a skill is, apart from its learned networks."""

    name: str
    env_id: str
    state_indices: tuple[int, ...]
    """the skill's observation is the task observation at these indices"""
    achieved: slice
    """the part of the task observation the skill's sub-goal is about"""
    controls_gripper: bool
    step_limit: int
    threshold: float
    goal_box: GoalBox
    """per state, the box of sub-goals (the skill's goal space)"""
    biased_goals: BiasedGoals | None = None
    """the authors' state-biased sub-goals, where they differ from the box"""

    def state(self, task_obs: ArrayOrTensor) -> ArrayOrTensor:
        return task_obs[..., list(self.state_indices)]

    def goals_from_unit(self, states: torch.Tensor, unit: torch.Tensor) -> torch.Tensor:
        """Sub-goals at the relative positions ``unit`` in [0, 1]^3 of each state's box."""
        low, high = self.goal_box(states)
        return low + unit * (high - low)

    def sample_goals(
        self,
        states: torch.Tensor,
        task_goals: torch.Tensor,
        mode: GoalSampling,
        generator: torch.Generator,
    ) -> torch.Tensor:
        """Batched sub-goals: uniform over the goal space, or state-biased."""
        if mode == "state_biased" and self.biased_goals is not None:
            return self.biased_goals(states, task_goals, generator)
        unit = torch.rand(len(states), 3, generator=generator)
        return self.goals_from_unit(states, unit)


def _range(part: slice) -> tuple[int, ...]:
    return tuple(range(part.start, part.stop))


SKILLS: dict[str, SkillSpec] = {
    "transit": SkillSpec(
        name="transit",
        env_id=Transit.env_id,
        state_indices=_range(ObservationLayout.GRIP_POS) + _range(ObservationLayout.GRIP_VEL),
        achieved=ObservationLayout.GRIP_POS,
        controls_gripper=False,
        step_limit=Transit.episode_steps,
        threshold=Transit.distance_threshold,
        goal_box=_fixed_box(Workspace.low, Workspace.high),
        biased_goals=transit_near_object,
    ),
    "grasp": SkillSpec(
        name="grasp",
        env_id=Grasp.env_id,
        state_indices=tuple(range(ObservationLayout.SIZE)),
        achieved=ObservationLayout.OBJECT_POS,
        controls_gripper=True,
        step_limit=Grasp.episode_steps,
        threshold=Grasp.distance_threshold,
        goal_box=grasp_box,
    ),
    "transfer": SkillSpec(
        name="transfer",
        env_id=Transfer.env_id,
        state_indices=tuple(range(ObservationLayout.SIZE)),
        achieved=ObservationLayout.OBJECT_POS,
        controls_gripper=False,
        step_limit=Transfer.episode_steps,
        threshold=Transfer.distance_threshold,
        goal_box=_fixed_box(Transfer.goal_low, Transfer.goal_high),
        biased_goals=transfer_near_goal,
    ),
}

SKILL_SETS: dict[str, tuple[str, ...]] = {
    "K1": ("transit", "grasp", "transfer"),
    "K2": ("grasp", "transfer"),
    "K3": ("transit", "transfer"),
}


def check_skill_set(name: str) -> str:
    """Pydantic-style check: the name, or ValueError naming the allowed ones."""
    if name not in SKILL_SETS:
        allowed = ", ".join(f"{key} = {{{', '.join(value)}}}" for key, value in SKILL_SETS.items())
        raise ValueError(f"unknown skill set '{name}'; allowed: {allowed}")
    return name


def skill_spec(name: str) -> SkillSpec:
    if name not in SKILLS:
        raise WorkbenchInputError(f"unknown skill '{name}'; allowed: {', '.join(SKILLS)}")
    return SKILLS[name]

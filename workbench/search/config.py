"""The look-ahead search's config (a profile's ``lookahead.search``)."""

from __future__ import annotations

import re
from typing import Literal

from pydantic import Field, field_validator

from workbench.config import MAX_WEIGHT, StrictModel
from workbench.skills.library import GoalSampling

MAX_BRANCHING = 1_000
MAX_HEIGHT = 20
"""Bounds of B and H each; what a tree of both may hold is checked against the machine's
memory before a run starts (``worst_case_nodes``)."""


class SearchConfig(StrictModel):
    """Shape and scoring of the look-ahead tree."""

    branching_factor: int = Field(
        5, ge=1, le=MAX_BRANCHING, description="children sampled per open node (B)"
    )
    max_height: int = Field(
        3, ge=1, le=MAX_HEIGHT, description="levels of the tree (H; authors' code: 3)"
    )
    success_threshold: float = Field(
        0.5, ge=0, lt=1, description="children with u <= this are pruned"
    )
    value_weight: float = Field(
        0.0,
        ge=0,
        le=MAX_WEIGHT,
        description="weight of the skill critics' edge values (paper: 1; authors' code: 0)",
    )
    final_weight: float = Field(
        1.0, ge=0, le=MAX_WEIGHT, description="weight of r_final = -distance to goal"
    )
    goal_sampling: GoalSampling = Field(
        "uniform", description="sub-goals uniform over each goal space, or the authors' biased"
    )
    availability: Literal["any", "grasp_state"] = Field(
        "any", description="which skills may be sampled: any, or the authors' rule by grasp"
    )
    availability_state: Literal["parent", "root"] = Field(
        "parent",
        description="the state the grasp_state rule reads: each child's parent (its predicted "
        "state), or the root, the real state, at every level (the authors' code: "
        "env.obj_grasped(state) in HER/planning/MC_planning_with_memories_traj.py)",
    )
    goal_leaves: bool = Field(
        False,
        description="a child whose predicted state reaches the task's goal is a leaf, not "
        "expanded further (the authors' planner: calc_reward(next_state) == 0 goes to its "
        "leaf list before height H); off: every kept child is expanded to H",
    )
    choose: Literal["best_leaf", "last_leaf"] = Field(
        "best_leaf", description="path to the max-utility leaf, or the authors' last leaf"
    )
    device: str = Field(
        "cpu",
        exclude=True,  # not part of a run's identity: it changes the speed, not the method
        description="where the search's networks (u, T, the skill critics) run: cpu, or cuda "
        "/ cuda:N where torch sees a CUDA device; the sampling stays on the CPU, so a tree's "
        "random draws are the same on either",
    )

    def worst_case_nodes(self) -> int:
        """Nodes of a tree that no child of is pruned: B + B^2 + ... + B^H."""
        return sum(self.branching_factor**level for level in range(1, self.max_height + 1))

    @field_validator("device")
    @classmethod
    def _device_here(cls, value: str) -> str:
        return check_device(value)


def check_device(value: str) -> str:
    """``value`` if it names the CPU or a CUDA device torch sees here, else a ValueError."""
    if value == "cpu":
        return value
    if not re.fullmatch(r"cuda(:\d+)?", value):
        raise ValueError(f"'{value}' is not a device (allowed: cpu, cuda, cuda:N)")
    import torch  # only where a device is asked for: configs load without torch

    if not torch.cuda.is_available():
        raise ValueError(f"'{value}': torch sees no CUDA device here (allowed: cpu)")
    return value

"""What the search predicted its first skill would reach, against what the rollout shows.

The explorer hands the env to the chosen path's first skill at the planning step; the skill
acts until the label changes or the next plan (a skill that stops can be planned again at once,
with the same label), or the episode ends. The actual outcome is the state after its last
action, read from the recorded body poses at the grip site and at the object's site, the same
points the observation's ``GRIP_POS`` and ``OBJECT_POS`` hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dashboard.records import Rollout
from dashboard.scene import site_position
from workbench.envs.robot import ObservationLayout

GRIP_SITE, OBJECT_SITE = "robot0:grip", "object0"


@dataclass(frozen=True)
class Outcome:
    skill: str
    subgoal: np.ndarray
    start: int  # planning step: the skill's first action
    end: int  # pose index after its last action
    predicted_gripper: np.ndarray
    predicted_object: np.ndarray
    actual_gripper: np.ndarray
    actual_object: np.ndarray

    @property
    def gripper_error(self) -> float:
        return float(np.linalg.norm(self.predicted_gripper - self.actual_gripper))

    @property
    def object_error(self) -> float:
        return float(np.linalg.norm(self.predicted_object - self.actual_object))

    def describe(self) -> str:
        """Markdown for the GUI."""

        def vec(v: np.ndarray) -> str:
            return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"

        return "\n".join(
            [
                f"**executed: {self.skill}** towards {vec(self.subgoal)}, "
                f"steps {self.start}-{self.end - 1}",
                f"- gripper: predicted {vec(self.predicted_gripper)}, "
                f"reached {vec(self.actual_gripper)}, error {self.gripper_error:.3f} m",
                f"- object: predicted {vec(self.predicted_object)}, "
                f"reached {vec(self.actual_object)}, error {self.object_error:.3f} m",
            ]
        )


def skill_end(rollout: Rollout, start: int, skill: str) -> int:
    """Pose index after the last action of the skill that started at ``start``."""
    planned = {step for step, _ in rollout.trees}
    for step in range(start + 1, rollout.steps):
        if rollout.labels[step] != skill or step in planned:
            return step
    return rollout.steps


def executed_outcome(rollout: Rollout, tree_index: int, model: mujoco.MjModel) -> Outcome | None:
    """The outcome of tree ``tree_index``'s first skill; None without a chosen path or poses."""
    start, tree = rollout.trees[tree_index]
    first = tree.first_step
    if first is None or rollout.poses is None:
        return None
    skill, subgoal, predicted = first
    end = skill_end(rollout, start, skill)
    poses = rollout.poses[end]
    return Outcome(
        skill=skill,
        subgoal=np.asarray(subgoal),
        start=start,
        end=end,
        predicted_gripper=np.asarray(predicted[ObservationLayout.GRIP_POS], dtype=float),
        predicted_object=np.asarray(predicted[ObservationLayout.OBJECT_POS], dtype=float),
        actual_gripper=site_position(model, poses, GRIP_SITE),
        actual_object=site_position(model, poses, OBJECT_SITE),
    )

"""Scripted controllers that use only the goal observation: approach, grasp, carry, place.

They prove every task solvable with this physics and serve as test oracles. Each is a pure
function of the observation dict (no memory), so it can take over at any step. A controller
given an obstacle (the raised wall of the high-wall variant) routes every move around its
footprint; without one it goes straight, which the raised wall blocks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from workbench.envs.robot import POSITION_SCALE
from workbench.envs.scene import TABLE_TOP_Z, Container

Controller = Callable[[dict[str, np.ndarray]], np.ndarray]
"""A goal observation -> an action."""

CARRY_Z = TABLE_TOP_Z + 0.12  # clears the container's low walls with an object in hand
OPEN, CLOSE = 1.0, -1.0
PRESS = 0.004
LOW_GOAL_Z = TABLE_TOP_Z + 0.08  # goals below: placed from above, clearing walls and objects
# The arm's links reach further from the grip site along x (wrist, gripper body) than along y.
CLEARANCE_X, CLEARANCE_Y = 0.14, 0.05


def move_towards(grip: np.ndarray, target: np.ndarray, grip_command: float) -> np.ndarray:
    step = np.clip((np.asarray(target) - grip) / POSITION_SCALE, -1.0, 1.0)
    return np.array([*step, grip_command], dtype=np.float32)


def holding(obs: np.ndarray) -> bool:
    """Object between closed fingers: close to the grip site, fingers near the object's width."""
    relative, fingers = obs[6:9], obs[9:11]
    return bool(np.linalg.norm(relative) < 0.03 and 0.02 < fingers.sum() < 0.07)


def pick_target(obs: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Where to move and how to grip to bring the object into the hand; None once held."""
    grip, obj = obs[0:3], obs[3:6]
    if holding(obs):
        return None
    above = obj + [0.0, 0.0, 0.06]
    if np.linalg.norm(grip[:2] - obj[:2]) > 0.012:
        if grip[2] < obj[2] + 0.03:  # too low to move sideways: rise first
            return np.array([*grip[:2], above[2]]), OPEN
        return above, OPEN
    if grip[2] - obj[2] > 0.008 or np.linalg.norm(grip[:2] - obj[:2]) > 0.008:
        return obj, OPEN  # centred before closing: an off-centre grasp slips when placing
    return grip, CLOSE


def carry_target(grip: np.ndarray, obj: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, float]:
    """Goals in the air are approached straight. Goals on the table (in a container, on B) are
    approached from above at the carry height (straight up first when near the table), then
    the object (not the gripper: it may sit off-centre in the hand) is lowered onto the goal,
    pressing a few millimetres so that it touches what it is placed on."""
    placed = goal + (grip - obj) - [0.0, 0.0, PRESS]
    if goal[2] > LOW_GOAL_Z:
        return placed, CLOSE
    if np.linalg.norm(obj[:2] - goal[:2]) > 0.01:
        height = max(CARRY_Z, placed[2])
        if grip[2] < min(height, TABLE_TOP_Z + 0.07) - 0.015:
            return np.array([*grip[:2], height]), CLOSE
        return np.array([*placed[:2], height]), CLOSE
    return placed, CLOSE


def _resting_on_goal(obj: np.ndarray, goal: np.ndarray) -> bool:
    """A placed object just above a supported goal (a container's floor, B's top): dropping it
    the last few millimetres lands it there."""
    above = obj[2] - goal[2]
    return bool(np.linalg.norm(obj[:2] - goal[:2]) < 0.008 and -0.002 < above < 0.005)


@dataclass(frozen=True)
class Footprint:
    """An obstacle's xy rectangle, grown by the arm's clearance."""

    x_low: float
    x_high: float
    y_low: float
    y_high: float

    @classmethod
    def of_raised_wall(cls, container: Container) -> Footprint:
        (centre, half) = container.raised_wall()
        return cls(
            centre[0] - half[0] - CLEARANCE_X,
            centre[0] + half[0] + CLEARANCE_X,
            centre[1] - half[1] - CLEARANCE_Y,
            centre[1] + half[1] + CLEARANCE_Y,
        )

    def crossed_by(self, start: np.ndarray, end: np.ndarray) -> bool:
        """Whether the xy segment start -> end passes through the rectangle."""
        for t in np.linspace(0.0, 1.0, 41):
            x, y = start[:2] + t * (end[:2] - start[:2])
            if self.x_low < x < self.x_high and self.y_low < y < self.y_high:
                return True
        return False

    def detour(self, grip: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The target itself if the way is clear, else a waypoint around the obstacle's low-x
        end: the arm's links trail the gripper towards the robot (low x), so passing on that
        side never swings them over the obstacle."""
        if not self.crossed_by(grip, target):
            return target
        end_x = self.x_low
        height = max(grip[2], target[2])
        if abs(grip[0] - end_x) > 0.015:
            return np.array([end_x, grip[1], height])
        return np.array([end_x, target[1], height])


@dataclass(frozen=True)
class ScriptedController:
    """Pick the object, carry it to the desired goal, every move routed around ``obstacle``;
    with ``release_on_goal`` (goals that rest on something) let go once it is there."""

    obstacle: Footprint | None = None
    release_on_goal: bool = False

    def __call__(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        obs, goal = observation["observation"], observation["desired_goal"]
        grip, obj = obs[0:3], obs[3:6]
        if self.release_on_goal and _resting_on_goal(obj, goal):
            return np.array([0.0, 0.0, 0.0, OPEN], dtype=np.float32)  # let it settle there
        target, command = pick_target(obs) or carry_target(grip, obj, goal)
        if self.obstacle is not None:
            target = self.obstacle.detour(grip, target)
        return move_towards(grip, target, command)


def transit_controller(observation: dict[str, np.ndarray]) -> np.ndarray:
    grip, goal = observation["observation"][0:3], observation["desired_goal"]
    return move_towards(grip, goal, OPEN)[:3]


def transfer_controller(observation: dict[str, np.ndarray]) -> np.ndarray:
    """Carry the held object to the goal (the fingers stay as they are)."""
    return ScriptedController()(observation)[:3]

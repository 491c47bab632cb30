"""The paper's skills and tasks: start and goal distributions, goals, success tests.

Every task sees the scene through a :class:`FetchArm`. Success tests are vectorised over any
batch shape of (achieved goal, desired goal, info) so that ``compute_reward`` can rescore
relabelled goals; what a test needs beyond the goal (contact with B for stacking) travels in
``info`` under the keys named by ``reward_info_keys``.

Frame: the Fetch table's top is at z = 0.4; regions below are in world coordinates. Sizes in
metres. Where the paper and its authors' code differ, the default and the constructor argument
for the other are listed in docs/fidelity.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from workbench.envs.robot import FetchArm
from workbench.envs.scene import TABLE_TOP_Z, Container, SceneSpec
from workbench.envs.scripted import (
    Controller,
    Footprint,
    ScriptedController,
    transfer_controller,
    transit_controller,
)
from workbench.errors import WorkbenchInputError

TABLE_XY_LOW = np.array([1.10, 0.50])
TABLE_XY_HIGH = np.array(
    [1.45, 1.00]
)  # 10 cm inside the table edge: the arm at full stretch tips objects off
HALF = 0.025  # object half-size
CONTAINER = Container()


MAX_SEPARATION = float(np.linalg.norm(TABLE_XY_HIGH - TABLE_XY_LOW)) / 2
"""The most a task may ask starts and goals to lie apart: half the diagonal of the table area
objects start on (0.305 m). Further, a start may be unreachable from where the gripper or the
object is, and sampling it would fail mid-run."""
SEPARATIONS = ("min_separation", "min_distance")
THRESHOLDS = ("distance_threshold", "xy_threshold", "height_threshold")
MAX_EPISODE_STEPS = 10_000


def _check_distances(task: object) -> None:
    """Every threshold of ``task`` a finite distance > 0 m, every separation in [0,
    MAX_SEPARATION] m."""
    for name in (*THRESHOLDS, *SEPARATIONS):
        value = getattr(task, name, None)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise WorkbenchInputError(f"{name} must be a distance in metres, got {value!r}")
        if name in THRESHOLDS and not 0 < value < math.inf:
            raise WorkbenchInputError(f"{name} must be a finite distance > 0 m, got {value}")
        if name in SEPARATIONS and not 0 <= value <= MAX_SEPARATION:
            raise WorkbenchInputError(
                f"{name} must be in [0, {MAX_SEPARATION:.3f}] m (half the diagonal of the table "
                f"area objects start on), got {value}"
            )


def _check_flag(name: str, value: object) -> None:
    if not isinstance(value, bool):
        raise WorkbenchInputError(f"{name} must be true or false, got {value!r}")


def _check_probability(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise WorkbenchInputError(f"{name} must be in [0, 1], got {value}")


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)


def _sample_away(
    rng: np.random.Generator,
    low: np.ndarray,
    high: np.ndarray,
    away_from: list[np.ndarray],
    min_distance: float,
    dims: int | None = None,
) -> np.ndarray:
    """Uniform in [low, high] at least ``min_distance`` (in the first ``dims`` coordinates)
    from every point of ``away_from``."""
    for _ in range(1000):
        point = rng.uniform(low, high)
        if all(_distance(point[:dims], p[:dims]) >= min_distance for p in away_from):
            return point
    raise RuntimeError(f"no point in {low}-{high} is {min_distance} m away from {away_from}")


def grasp_in_air(arm: FetchArm, position: np.ndarray) -> None:
    """Start state with the object held in the closed gripper at ``position``: the fingers are
    set against the object's faces before the physics runs, so it cannot slip while they close."""
    arm.move_gripper_to(position, opening=1.0, steps=300)
    arm.place_object("object0", arm.grip_pos())
    arm.data.qpos[arm.finger_qpos] = arm.scene.object_half_size
    arm.move_gripper_to(position, opening=-1.0, steps=100)


def gripper_at_object(arm: FetchArm, object_xy: np.ndarray) -> None:
    """Start state with the object on the table and the open gripper around it."""
    obj = np.array([*object_xy, TABLE_TOP_Z + HALF])
    arm.place_object("object0", obj)
    arm.move_gripper_to(obj + [0.0, 0.0, 0.08], opening=1.0, steps=250)
    arm.move_gripper_to(obj, opening=1.0, steps=200)


@dataclass
class Task:
    """Base of all tasks: gripper starts at home, object0 is the thing to move.

    A task class is its own registration: ``env_id`` (registered with gymnasium by
    ``workbench.envs.registry``, ``episode_steps`` as its time limit), ``test_variant`` (the
    arguments of the start distribution the paper evaluates on), ``skill_scene`` (a skill's
    training scene rather than a task) and its scripted controller (``scripted_controller``).
    """

    env_id: ClassVar[str]
    test_variant: ClassVar[dict[str, object]] = {}
    skill_scene: ClassVar[bool] = False
    releases_on_goal: ClassVar[bool] = False
    """Its goals rest on something, so the scripted controller lets go there."""

    episode_steps: int = 50
    distance_threshold: float = 0.03
    scene: SceneSpec = field(default_factory=SceneSpec)
    action_dim: int = 4
    reward_info_keys: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not 0 < self.episode_steps <= MAX_EPISODE_STEPS:
            raise WorkbenchInputError(
                f"episode_steps must be in [1, {MAX_EPISODE_STEPS}], got {self.episode_steps}"
            )
        _check_distances(self)

    def observe(self, arm: FetchArm) -> np.ndarray:
        return arm.observation()

    def achieved_goal(self, arm: FetchArm) -> np.ndarray:
        return arm.object_pos()

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def step_info(self, arm: FetchArm) -> dict[str, float]:
        return {}

    def success(self, achieved: np.ndarray, goal: np.ndarray, info: dict) -> np.ndarray:
        return (_distance(achieved, goal) < self.distance_threshold).astype(np.float32)

    def scripted_controller(self) -> Controller:
        """A controller that solves the task from its goal observation alone (a test oracle):
        pick, carry (around a raised wall), and let go where the goal rests on something."""
        container = getattr(self, "container", None)
        if container is not None and container.high_wall_height is not None:
            obstacle = Footprint.of_raised_wall(container)
            return ScriptedController(obstacle, release_on_goal=self.releases_on_goal)
        return ScriptedController(release_on_goal=self.releases_on_goal)


# ---- skills -------------------------------------------------------------------------------


@dataclass
class Transit(Task):
    """Move the gripper to a 3-D point; gripper-only state, no gripper control."""

    env_id: ClassVar[str] = "workbench/Transit-v0"
    skill_scene: ClassVar[bool] = True

    episode_steps: int = 20
    distance_threshold: float = 0.02
    scene: SceneSpec = field(default_factory=lambda: SceneSpec(objects=()))
    action_dim: int = 3

    def observe(self, arm: FetchArm) -> np.ndarray:
        grip_vel = arm.site_velocity(arm.grip_site)[0] * arm.dt
        return np.concatenate([arm.grip_pos(), grip_vel])

    def achieved_goal(self, arm: FetchArm) -> np.ndarray:
        return arm.grip_pos()

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        arm.move_gripper_to(rng.uniform(arm.workspace.low, arm.workspace.high), 1.0, steps=300)

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(arm.workspace.low, arm.workspace.high)

    def scripted_controller(self) -> Controller:
        return transit_controller


@dataclass
class Grasp(Task):
    """Start with the open gripper around the object; lift it to a height above the table."""

    env_id: ClassVar[str] = "workbench/Grasp-v0"
    skill_scene: ClassVar[bool] = True

    episode_steps: int = 20
    lift_range: tuple[float, float] = (0.03, 0.10)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.lift_range[0] <= self.lift_range[1]:
            raise WorkbenchInputError(f"lift_range must be 0 < low <= high, got {self.lift_range}")

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        gripper_at_object(arm, rng.uniform(TABLE_XY_LOW, TABLE_XY_HIGH))

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        return arm.object_pos() + [0.0, 0.0, rng.uniform(*self.lift_range)]


@dataclass
class Transfer(Task):
    """Start with the object in hand; carry it to a 3-D point. The action is 3-D: the fingers
    stay closed on the object (an action abstraction, as transit's; with grip control the
    untrained policy's grip of ~0 releases the object at once and the skill barely learns)."""

    env_id: ClassVar[str] = "workbench/Transfer-v0"
    skill_scene: ClassVar[bool] = True

    episode_steps: int = 10
    action_dim: int = 3
    goal_low: tuple[float, float, float] = (1.15, 0.55, TABLE_TOP_Z + 0.03)
    goal_high: tuple[float, float, float] = (1.45, 0.95, TABLE_TOP_Z + 0.15)

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        grasp_in_air(arm, rng.uniform(self.goal_low, self.goal_high))

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.goal_low, self.goal_high)

    def scripted_controller(self) -> Controller:
        return transfer_controller


# ---- tasks --------------------------------------------------------------------------------


@dataclass
class PickAndMove(Task):
    """Reach the object, grasp it, move it to a 3-D target."""

    env_id: ClassVar[str] = "workbench/PickAndMove-v0"

    in_hand_probability: float = 0.5
    min_separation: float = 0.25
    target_height: tuple[float, float] = (HALF, 0.20)

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_probability("in_hand_probability", self.in_hand_probability)

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        if rng.random() < self.in_hand_probability:
            low = [*TABLE_XY_LOW, TABLE_TOP_Z + 0.05]
            high = [*TABLE_XY_HIGH, TABLE_TOP_Z + 0.15]
            grasp_in_air(arm, rng.uniform(low, high))
            return
        xy = _sample_away(
            rng, TABLE_XY_LOW, TABLE_XY_HIGH, [arm.grip_pos()[:2]], self.min_separation
        )
        arm.place_object("object0", np.array([*xy, TABLE_TOP_Z + HALF]))

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        low = [*TABLE_XY_LOW, TABLE_TOP_Z + self.target_height[0]]
        high = [*TABLE_XY_HIGH, TABLE_TOP_Z + self.target_height[1]]
        return _sample_away(
            rng, np.array(low), np.array(high), [arm.object_pos()], self.min_separation
        )


@dataclass
class PutAInsideB(Task):
    """Put the object inside the fixed container: xy within ``xy_threshold`` of its centre and
    less than ``height_threshold`` above its floor."""

    env_id: ClassVar[str] = "workbench/PutAInsideB-v0"
    test_variant: ClassVar[dict[str, object]] = {"in_hand_probability": 0.0}
    releases_on_goal: ClassVar[bool] = True

    xy_threshold: float = 0.05
    height_threshold: float = 0.02
    in_hand_probability: float = 0.5
    min_distance: float = 0.2
    container: Container = CONTAINER

    def __post_init__(self) -> None:
        self.scene = SceneSpec(container=self.container)
        super().__post_init__()
        _check_probability("in_hand_probability", self.in_hand_probability)

    def _goal(self) -> np.ndarray:
        return np.array([*self.container.center_xy, self.container.floor_z + HALF])

    def _start_region(self) -> tuple[np.ndarray, np.ndarray]:
        return TABLE_XY_LOW, TABLE_XY_HIGH

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        centre = np.asarray(self.container.center_xy)
        low, high = self._start_region()
        xy = _sample_away(rng, low, high, [centre], self.min_distance)
        if rng.random() < self.in_hand_probability:
            grasp_in_air(arm, np.array([*xy, TABLE_TOP_Z + rng.uniform(0.05, 0.15)]))
        else:
            arm.place_object("object0", np.array([*xy, TABLE_TOP_Z + HALF]))

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        return self._goal()

    def success(self, achieved: np.ndarray, goal: np.ndarray, info: dict) -> np.ndarray:
        achieved, goal = np.asarray(achieved), np.asarray(goal)
        near = _distance(achieved[..., :2], goal[..., :2]) < self.xy_threshold
        low = (achieved[..., 2] - goal[..., 2]) < self.height_threshold
        return (near & low).astype(np.float32)


@dataclass
class PutAInsideBHighWall(PutAInsideB):
    """Put A inside B with the container's high-y wall too high to pass over (higher than the
    workspace ceiling); the object starts on that side, so the wall stands in the way."""

    env_id: ClassVar[str] = "workbench/PutAInsideBHighWall-v0"

    container: Container = field(default_factory=lambda: Container(high_wall_height=0.35))

    def _start_region(self) -> tuple[np.ndarray, np.ndarray]:
        """Behind the raised (low-y) wall, within its span, so that it stands between the
        object and the container."""
        (cx, cy), inner = self.container.center_xy, self.container.inner_half_size
        low = np.array([cx - inner, TABLE_XY_LOW[1]])
        return low, np.array([cx + inner, cy - inner - 0.07])


@dataclass
class StackAOnB(Task):
    """Put the object on the fixed box B: within the threshold of B's top centre, touching B.

    Every goal the env draws is B's top centre; a hindsight goal (where the object was) mostly
    lies elsewhere, where the object can meet it only off B. ``hindsight_contact=True`` (the
    test as written, for every goal) asks such a goal for the touch too, so hindsight rewards
    only where the object already lay on B; ``False`` asks it of goals on B's top alone, so
    the env's own goals are tested as the paper tests them and a goal off B rewards the
    distance, as on Pick and Move. ``contact=False`` drops the touch from every test, a
    diagnosis rather than the paper's task."""

    env_id: ClassVar[str] = "workbench/StackAOnB-v0"
    releases_on_goal: ClassVar[bool] = True

    b_position: tuple[float, float] = (1.3, 0.95)
    in_hand_probability: float = 0.0
    min_distance: float = 0.2
    contact: bool = True
    hindsight_contact: bool = True
    reward_info_keys: tuple[str, ...] = ("touching_b",)

    def __post_init__(self) -> None:
        self.scene = SceneSpec(objects=("object0", "object1"), fixed_objects=("object1",))
        super().__post_init__()
        _check_probability("in_hand_probability", self.in_hand_probability)
        _check_flag("contact", self.contact)
        _check_flag("hindsight_contact", self.hindsight_contact)

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        arm.place_fixed_object("object1", np.array([*self.b_position, TABLE_TOP_Z + HALF]))
        xy = _sample_away(
            rng, TABLE_XY_LOW, TABLE_XY_HIGH, [np.array(self.b_position)], self.min_distance
        )
        if rng.random() < self.in_hand_probability:
            grasp_in_air(arm, np.array([*xy, TABLE_TOP_Z + rng.uniform(0.08, 0.15)]))
        else:
            arm.place_object("object0", np.array([*xy, TABLE_TOP_Z + HALF]))

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        return self.top_of_b()

    def top_of_b(self) -> np.ndarray:
        """Where the object's centre lies when it sits on B: every goal the env draws."""
        return np.array([*self.b_position, TABLE_TOP_Z + 3 * HALF])

    def step_info(self, arm: FetchArm) -> dict[str, float]:
        return {"touching_b": float(arm.in_contact("object0", "object1"))}

    def success(self, achieved: np.ndarray, goal: np.ndarray, info: dict) -> np.ndarray:
        close = _distance(achieved, goal) < self.distance_threshold
        if not self.contact:
            return close.astype(np.float32)
        touching = np.asarray(info["touching_b"]) > 0.5
        if not self.hindsight_contact:  # a goal off B's top (only hindsight's) asks no touch
            touching = touching | (_distance(goal, self.top_of_b()) >= self.distance_threshold)
        return (close & touching).astype(np.float32)


@dataclass
class TakeAOutOfB(Task):
    """The object starts inside the container; move it to a 3-D target outside."""

    env_id: ClassVar[str] = "workbench/TakeAOutOfB-v0"

    container: Container = CONTAINER
    target_height: tuple[float, float] = (HALF, 0.20)

    def __post_init__(self) -> None:
        self.scene = SceneSpec(container=self.container)
        super().__post_init__()

    def reset(self, arm: FetchArm, rng: np.random.Generator) -> None:
        spread = self.container.inner_half_size - HALF - 0.03  # room for the open fingers
        xy = np.asarray(self.container.center_xy) + rng.uniform(-spread, spread, 2)
        arm.place_object("object0", np.array([*xy, TABLE_TOP_Z + HALF]))

    def sample_goal(self, arm: FetchArm, rng: np.random.Generator) -> np.ndarray:
        centre = np.asarray(self.container.center_xy)
        low = np.array([*TABLE_XY_LOW, TABLE_TOP_Z + self.target_height[0]])
        high = np.array([*TABLE_XY_HIGH, TABLE_TOP_Z + self.target_height[1]])
        return _sample_away(rng, low, high, [centre], self.container.inner_half_size + 0.1, 2)


TASKS: dict[str, type[Task]] = {
    "transit": Transit,
    "grasp": Grasp,
    "transfer": Transfer,
    "pick_and_move": PickAndMove,
    "put_a_inside_b": PutAInsideB,
    "put_a_inside_b_high_wall": PutAInsideBHighWall,
    "stack_a_on_b": StackAOnB,
    "take_a_out_of_b": TakeAOutOfB,
}


def make_task(name: str, **kwargs: Any) -> Task:
    if name not in TASKS:
        raise WorkbenchInputError(f"unknown task '{name}'; allowed: {', '.join(TASKS)}")
    try:
        return TASKS[name](**kwargs)
    except TypeError as error:
        raise WorkbenchInputError(f"task '{name}': {error}") from None

"""Scenes: the Fetch arm and table that ship with gymnasium-robotics, composed with MjSpec.

The robot's MJCF and meshes are loaded from the installed gymnasium-robotics package (MIT
licence), not copied. Scenes add to it what a task needs: the objects (boxes), a container
(four walls and a floor on the table), and for the high-wall variant one wall raised so the arm
cannot pass over it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from workbench.errors import WorkbenchInputError

TABLE_TOP_Z = 0.4  # the Fetch table: centre z 0.2, half-height 0.2
TIMESTEP = 0.002
WALL_THICKNESS = 0.01
RAISED_WALL = "left"  # the low-y wall
OBJECT_COLORS = {"object0": (0.8, 0.15, 0.15, 1.0), "object1": (0.5, 0.2, 0.7, 1.0)}


def fetch_scene_file() -> Path:
    import gymnasium_robotics

    return (
        Path(gymnasium_robotics.__file__).parent
        / "envs"
        / "assets"
        / "fetch"
        / "pick_and_place.xml"
    )


@dataclass(frozen=True)
class Container:
    """An open box on the table: inner half-size, wall height, and optionally its low-y wall
    raised to ``high_wall_height``. The box sits in front of the robot, on the line of its
    reach, so that a raised wall along that line blocks what is carried across it while the
    arm's own links, which trail the gripper towards the robot, can still reach into the box.
    """

    center_xy: tuple[float, float] = (1.3, 0.75)
    inner_half_size: float = 0.08
    wall_height: float = 0.03
    high_wall_height: float | None = None

    def __post_init__(self) -> None:
        if self.inner_half_size <= 0:
            raise WorkbenchInputError(
                f"container inner_half_size must be > 0, got {self.inner_half_size}"
            )
        if self.wall_height <= 0:
            raise WorkbenchInputError(
                f"container wall_height must be > 0 (above the table), got {self.wall_height}"
            )
        if self.high_wall_height is not None and self.high_wall_height <= self.wall_height:
            raise WorkbenchInputError(
                f"high_wall_height must exceed wall_height ({self.wall_height}), "
                f"got {self.high_wall_height}"
            )

    @property
    def floor_z(self) -> float:
        return TABLE_TOP_Z

    def raised_wall(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half-sizes) of the raised wall."""
        if self.high_wall_height is None:
            raise ValueError("this container has no raised wall")
        return next((c, h) for name, c, h in self.walls() if name == RAISED_WALL)

    def walls(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, centre, half-sizes) of the four walls."""
        cx, cy = self.center_xy
        reach = self.inner_half_size + WALL_THICKNESS
        span = self.inner_half_size + 2 * WALL_THICKNESS
        walls = []
        for name, (dx, dy), along_x in (
            ("near", (-reach, 0.0), False),
            ("far", (reach, 0.0), False),
            ("left", (0.0, -reach), True),
            ("right", (0.0, reach), True),
        ):
            height = self.wall_height
            if name == RAISED_WALL and self.high_wall_height is not None:
                height = self.high_wall_height
            half = (
                (span, WALL_THICKNESS, height / 2)
                if along_x
                else (WALL_THICKNESS, span, height / 2)
            )
            centre = np.array([cx + dx, cy + dy, TABLE_TOP_Z + height / 2])
            walls.append((name, centre, np.array(half)))
        return walls


@dataclass(frozen=True)
class SceneSpec:
    """What is on the table: named boxes (``object0`` is the one the tasks move) and an
    optional container."""

    objects: tuple[str, ...] = ("object0",)
    object_half_size: float = 0.025
    object_mass: float = 2.0
    fixed_objects: tuple[str, ...] = ()
    container: Container | None = None

    def __post_init__(self) -> None:
        if not 0.01 <= self.object_half_size <= 0.045:
            raise WorkbenchInputError(
                f"object_half_size must be in [0.01, 0.045] m (the gripper opens 0.1 m), "
                f"got {self.object_half_size}"
            )


def build_model(scene: SceneSpec) -> mujoco.MjModel:
    return _compile(scene)


@cache
def _compile(scene: SceneSpec) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(fetch_scene_file()))
    spec.option.timestep = TIMESTEP
    spec.delete(spec.body("object0"))
    world = spec.worldbody
    for name in scene.objects:
        body = world.add_body(name=name, pos=[1.3, 0.75, TABLE_TOP_Z + scene.object_half_size])
        if name not in scene.fixed_objects:
            body.add_freejoint(name=f"{name}:joint")
        rgba = OBJECT_COLORS.get(name, (0.3, 0.3, 0.3, 1.0))
        body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[scene.object_half_size] * 3,
            mass=scene.object_mass,
            condim=3,
            rgba=list(rgba),
        )
        body.add_site(name=name, size=[0.01, 0.01, 0.01], rgba=[1, 0, 0, 0])
    if scene.container is not None:
        for wall, centre, half in scene.container.walls():
            world.add_geom(
                name=f"container:{wall}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=centre.tolist(),
                size=half.tolist(),
                rgba=[0.35, 0.45, 0.8, 1.0],
            )
    return spec.compile()

"""A task's MuJoCo scene in viser, posed from a rollout record.

The geometry is read from the compiled model (boxes, spheres, capsules, cylinders, ellipsoids,
planes, meshes) and sent once, as children of one frame per body; replaying a step only moves
the body frames (viser skips poses that did not change), so playback sends a few small pose
messages per step, never geometry.
"""

from __future__ import annotations

import mujoco
import numpy as np
import viser

from workbench.envs.registry import WORKBENCH_ENVS
from workbench.envs.scene import build_model
from workbench.envs.tasks import make_task
from workbench.errors import WorkbenchInputError

GOAL_COLOR = (255, 40, 40)
GOAL_RADIUS = 0.03  # the tasks' success distance: the object's centre must end inside it
HIDDEN_GROUPS = 3  # MuJoCo's viewer shows geom groups 0-2 by default
DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)  # a geom's rgba when the MJCF leaves it to the material


def task_model(task: str) -> mujoco.MjModel:
    """The compiled scene of a workbench task id (the stock Fetch envs record no poses)."""
    if task not in WORKBENCH_ENVS:
        raise WorkbenchInputError(f"'{task}' records no body poses; replay needs a workbench task")
    return build_model(make_task(WORKBENCH_ENVS[task][0]).scene)


def geom_rgba(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """The colour MuJoCo renders: the material's unless the geom sets its own."""
    rgba = model.geom_rgba[geom]
    material = model.geom_matid[geom]
    if material >= 0 and np.allclose(rgba, DEFAULT_RGBA):
        return model.mat_rgba[material]
    return rgba


def visible_geoms(model: mujoco.MjModel) -> list[int]:
    """Geoms a viewer draws: visible groups, not fully transparent, not on a mocap body (the
    control target's markers, not part of the robot)."""
    return [
        geom
        for geom in range(model.ngeom)
        if model.geom_group[geom] < HIDDEN_GROUPS
        and geom_rgba(model, geom)[3] > 0
        and model.body_mocapid[model.geom_bodyid[geom]] < 0
    ]


def _node_name(model: mujoco.MjModel, body: int) -> str:
    name = model.body(body).name or f"body{body}"
    return f"{body:02d}-{name.replace(':', '-').replace('/', '-')}"


def site_position(model: mujoco.MjModel, poses: np.ndarray, site: str) -> np.ndarray:
    """World position of a site from one step's body poses ``[nbody, 7]``."""
    site_id = model.site(site).id
    body_pose = np.asarray(poses[model.site_bodyid[site_id]], dtype=np.float64)
    offset = np.zeros(3)
    mujoco.mju_rotVecQuat(offset, model.site_pos[site_id], body_pose[3:])
    return body_pose[:3] + offset


class SceneReplay:
    """One model's bodies and a goal marker under ``root``."""

    def __init__(self, scene: viser.SceneApi, model: mujoco.MjModel, root: str = "/replay"):
        self.model = model
        self.frame = scene.add_frame(root, show_axes=False)
        self.bodies = [
            scene.add_frame(f"{root}/bodies/{_node_name(model, body)}", show_axes=False)
            for body in range(model.nbody)
        ]
        self.geoms = {
            geom: _add_geom(
                scene, model, geom, f"{self.bodies[model.geom_bodyid[geom]].name}/g{geom}"
            )
            for geom in visible_geoms(model)
        }
        self.goal = scene.add_icosphere(
            f"{root}/goal", radius=GOAL_RADIUS, color=GOAL_COLOR, opacity=0.4
        )

    def show(self, poses: np.ndarray, goal: np.ndarray) -> None:
        """Place every body at ``poses`` ``[nbody, 7]`` and the goal marker at ``goal``."""
        if poses.shape != (self.model.nbody, 7):
            raise WorkbenchInputError(
                f"the record has poses of {poses.shape[0]} bodies, the scene {self.model.nbody}"
            )
        for frame, pose in zip(self.bodies, poses, strict=True):
            frame.position = pose[:3]
            frame.wxyz = pose[3:]
        self.goal.position = goal


def _add_geom(
    scene: viser.SceneApi, model: mujoco.MjModel, geom: int, name: str
) -> viser.SceneNodeHandle:
    rgba = geom_rgba(model, geom)
    style = {
        "color": tuple(int(c) for c in np.round(255 * rgba[:3])),
        "opacity": float(rgba[3]) if rgba[3] < 1 else None,
        "position": model.geom_pos[geom],
        "wxyz": model.geom_quat[geom],
    }
    size = model.geom_size[geom]
    kind = mujoco.mjtGeom(model.geom_type[geom])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return scene.add_box(name, dimensions=2 * size, **style)
    if kind == mujoco.mjtGeom.mjGEOM_PLANE:
        # size 0 means infinite in MuJoCo; a finite floor of a few metres reads the same.
        width, depth = (2 * float(s) if s > 0 else 4.0 for s in size[:2])
        return scene.add_box(name, dimensions=(width, depth, 1e-3), **style)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return scene.add_icosphere(name, radius=float(size[0]), **style)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return scene.add_icosphere(name, radius=1.0, scale=tuple(size), **style)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return scene.add_cylinder(name, radius=float(size[0]), height=2 * float(size[1]), **style)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        radius, half = float(size[0]), float(size[1])
        handle = scene.add_cylinder(name, radius=radius, height=2 * half, **style)
        for end, z in (("top", half), ("bottom", -half)):
            # the caps are the cylinder's children, so they sit at +-half along its axis
            scene.add_icosphere(
                f"{name}/{end}",
                radius=radius,
                color=style["color"],
                opacity=style["opacity"],
                position=(0.0, 0.0, z),
            )
        return handle
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        first, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        face, faces = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        return scene.add_mesh_simple(
            name,
            vertices=model.mesh_vert[first : first + count],
            faces=model.mesh_face[face : face + faces],
            **style,
        )
    raise WorkbenchInputError(f"geom {geom}: type {kind.name} is not drawn by the dashboard")

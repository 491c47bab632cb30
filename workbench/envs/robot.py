"""The Fetch arm in task space: a mocap weld moves the gripper, the fingers are position servos.

An action (dx, dy, dz, grip) in [-1, 1]^4 moves the gripper target by at most ``POSITION_SCALE``
per axis and step, clamped to the workspace box, with the gripper's orientation fixed; grip = -1
closes the fingers, +1 opens them. The same action is held for ``substeps`` physics steps
(paper: 75 x 0.002 s = 0.15 s per env step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import mujoco
import numpy as np
from gymnasium_robotics.utils.rotations import mat2euler

from workbench.envs.scene import TABLE_TOP_Z, SceneSpec, build_model

POSITION_SCALE = 0.05
FINGER_OPEN = 0.05  # finger joint position when fully open
GRIPPER_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)  # fingers pointing down
HOME_QPOS = {"robot0:slide0": 0.405, "robot0:slide1": 0.48, "robot0:slide2": 0.0}
GRIP_ACTION = 3  # the gripper command's index in a 4-D action
HOME_GRIP = np.array([1.15, 0.75, TABLE_TOP_Z + 0.13])
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


class ObservationLayout:
    """Where things sit in the 25-D observation of :meth:`FetchArm.observation` (every task's)."""

    GRIP_POS = slice(0, 3)
    OBJECT_POS = slice(3, 6)
    OBJECT_REL = slice(6, 9)  # object - grip
    FINGERS = slice(9, 11)
    GRIP_VEL = slice(20, 23)
    SIZE = 25


@dataclass(frozen=True)
class Workspace:
    """Box the gripper (its grip site) is kept inside."""

    low: tuple[float, float, float] = (1.05, 0.40, TABLE_TOP_Z + 0.012)
    high: tuple[float, float, float] = (1.55, 1.10, TABLE_TOP_Z + 0.35)

    def clip(self, position: np.ndarray) -> np.ndarray:
        return np.clip(position, self.low, self.high)


class FetchArm:
    """Model, data and control of one scene; everything the envs read comes through here."""

    def __init__(
        self, scene: SceneSpec, substeps: int = 75, workspace: Workspace = Workspace()
    ) -> None:
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.scene = scene
        self.substeps = substeps
        self.workspace = workspace
        self.model = build_model(scene)
        self.data = mujoco.MjData(self.model)
        self.dt = substeps * self.model.opt.timestep
        self.grip_site = self.model.site("robot0:grip").id
        self.gripper_body = self.model.body("robot0:gripper_link").id
        self.fingers = [
            self.model.joint(f"robot0:{side}_gripper_finger_joint") for side in ("l", "r")
        ]
        self.finger_qpos = np.array([j.qposadr[0] for j in self.fingers])
        self.finger_qvel = np.array([j.dofadr[0] for j in self.fingers])
        self.object_sites = {name: self.model.site(name).id for name in scene.objects}
        self.object_joints = {
            name: self.model.joint(f"{name}:joint")
            for name in scene.objects
            if name not in scene.fixed_objects
        }
        self.target_site = self.model.site("target0").id
        self.physics_seconds = 0.0  # in step_physics since the arm was made (for profiling)
        self.initial_state = self._settle_home()

    # -- state ---------------------------------------------------------------------------
    def _settle_home(self) -> np.ndarray:
        for name, value in HOME_QPOS.items():
            self.data.joint(name).qpos[:] = value
        self.model.eq_data[:, :] = 0.0
        self.model.eq_data[:, 6] = 1.0  # weld with no offset between mocap and gripper
        mujoco.mj_forward(self.model, self.data)
        self.move_gripper_to(HOME_GRIP, opening=1.0, steps=400)
        return self.get_state()

    def get_state(self) -> np.ndarray:
        """Full integration state (qpos, qvel, act, warm start, mocap, controls, time)."""
        state = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=np.float64), STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    def reset(self) -> None:
        self.set_state(self.initial_state)

    # -- control -------------------------------------------------------------------------
    def apply(self, action: np.ndarray) -> None:
        """One env step: move the gripper target, set the fingers (a 3-D action leaves them
        as they are), step the physics."""
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        grip = action[GRIP_ACTION] if len(action) > GRIP_ACTION else None
        self.set_gripper_target(self.grip_pos() + POSITION_SCALE * action[:3], grip)
        self.step_physics(self.substeps)

    def step_physics(self, steps: int) -> None:
        """``steps`` physics steps, then positions and velocities recomputed for the state
        reached (``mj_step`` leaves them at the state before its last step), so that what is
        observed is a function of the state alone and a restored state continues identically."""
        started = time.perf_counter()
        mujoco.mj_step(self.model, self.data, nstep=steps)
        mujoco.mj_forward(self.model, self.data)
        self.physics_seconds += time.perf_counter() - started

    def set_gripper_target(self, position: np.ndarray, grip: float | None) -> None:
        target = self.workspace.clip(position)
        offset = self.data.xpos[self.gripper_body] - self.grip_pos()
        self.data.mocap_pos[0] = target + offset
        self.data.mocap_quat[0] = GRIPPER_QUAT
        if grip is not None:
            self.data.ctrl[:2] = (float(np.clip(grip, -1.0, 1.0)) + 1.0) / 2.0 * FINGER_OPEN

    def move_gripper_to(self, position: np.ndarray, opening: float, steps: int) -> None:
        """Drive the gripper to ``position`` over ``steps`` physics steps (used to build start
        states: object in hand, gripper at the object)."""
        self.set_gripper_target(np.asarray(position, dtype=np.float64), opening)
        self.step_physics(steps)

    def place_object(self, name: str, position: np.ndarray) -> None:
        joint = self.object_joints[name]
        self.data.qpos[joint.qposadr[0] : joint.qposadr[0] + 7] = [*position, 1.0, 0.0, 0.0, 0.0]
        self.data.qvel[joint.dofadr[0] : joint.dofadr[0] + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def place_fixed_object(self, name: str, position: np.ndarray) -> None:
        body = self.model.body(name)
        self.model.body_pos[body.id] = position
        mujoco.mj_forward(self.model, self.data)

    def show_target(self, position: np.ndarray) -> None:
        site_offset = self.data.site_xpos[self.target_site] - self.model.site_pos[self.target_site]
        self.model.site_pos[self.target_site] = np.asarray(position) - site_offset

    # -- observation ---------------------------------------------------------------------
    def grip_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.grip_site].copy()

    def object_pos(self, name: str = "object0") -> np.ndarray:
        return self.data.site_xpos[self.object_sites[name]].copy()

    def finger_opening(self) -> np.ndarray:
        return self.data.qpos[self.finger_qpos].copy()

    def site_velocity(self, site: int) -> tuple[np.ndarray, np.ndarray]:
        velocity = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, site, velocity, 0)
        return velocity[3:], velocity[:3]  # linear, angular (world frame)

    def observation(self, name: str = "object0") -> np.ndarray:
        """25-D, Fetch's layout: grip pos, object pos, object - grip, finger qpos (2), object
        euler, object linear velocity relative to the gripper x dt, object angular velocity x
        dt, gripper velocity x dt, finger velocities x dt."""
        grip = self.grip_pos()
        grip_vel, _ = self.site_velocity(self.grip_site)
        grip_vel *= self.dt
        site = self.object_sites[name]
        obj = self.data.site_xpos[site].copy()
        obj_vel, obj_rot_vel = self.site_velocity(site)
        return np.concatenate(
            [
                grip,
                obj,
                obj - grip,
                self.finger_opening(),
                mat2euler(self.data.site_xmat[site].reshape(3, 3)),
                obj_vel * self.dt - grip_vel,
                obj_rot_vel * self.dt,
                grip_vel,
                self.data.qvel[self.finger_qvel] * self.dt,
            ]
        )

    def in_contact(self, first: str, second: str) -> bool:
        a, b = self.model.geom(first).id, self.model.geom(second).id
        g1, g2 = self.data.contact.geom1, self.data.contact.geom2
        return bool(np.any(((g1 == a) & (g2 == b)) | ((g1 == b) & (g2 == a))))

    def poses(self) -> np.ndarray:
        """Body poses [nbody, 7] (position, quaternion) as float32: the replay record."""
        return np.concatenate([self.data.xpos, self.data.xquat], axis=1).astype(np.float32)

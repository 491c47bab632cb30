"""A task in a Fetch scene as a gymnasium goal env.

Observation: a dict of ``observation``, ``achieved_goal`` and ``desired_goal``; reward 0 on
success, -1 otherwise; ``info["is_success"]``; and a vectorised ``compute_reward`` that returns
exactly what ``step`` returned for the same inputs. Episodes never terminate early: the time
limit of the registration ends them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium_robotics.core import GoalEnv

from workbench.envs.robot import FetchArm
from workbench.envs.scripted import Controller
from workbench.envs.tasks import Task, make_task

# a view of the table from the front right, the robot on the left
DEFAULT_CAMERA = {
    "distance": 1.5,
    "azimuth": 150.0,
    "elevation": -25.0,
    "lookat": (1.3, 0.75, 0.45),
}


class TaskEnv(GoalEnv):
    # frames per second at the default 75 substeps of 2 ms (0.15 s per step)
    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": round(1 / 0.15, 3),
    }

    def __init__(
        self,
        task: str | Task = "pick_and_move",
        substeps: int = 75,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        **task_kwargs: Any,
    ):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode {render_mode!r}; allowed: {', '.join(self.metadata['render_modes'])}"
            )
        self.render_mode, self.size = render_mode, (width, height)
        self._renderer: Any = None
        self.task = make_task(task, **task_kwargs) if isinstance(task, str) else task
        self.arm = FetchArm(self.task.scene, substeps)
        self.reward_info_keys = self.task.reward_info_keys
        self.goal = np.zeros(3)
        obs_dim = len(self.task.observe(self.arm))

        def unbounded(size: int) -> spaces.Box:
            return spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)

        self.observation_space = spaces.Dict(
            {
                "observation": unbounded(obs_dim),
                "achieved_goal": unbounded(3),
                "desired_goal": unbounded(3),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (self.task.action_dim,), np.float32)

    def _observation(self) -> dict[str, np.ndarray]:
        return {
            "observation": self.task.observe(self.arm),
            "achieved_goal": self.task.achieved_goal(self.arm),
            "desired_goal": self.goal.copy(),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self.arm.reset()
        self.task.reset(self.arm, self.np_random)
        self.goal = np.asarray(self.task.sample_goal(self.arm, self.np_random), dtype=np.float64)
        self.arm.show_target(self.goal)
        obs = self._observation()
        if self.render_mode == "human":
            self.render()
        return obs, self._info(obs)

    def _info(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        info: dict[str, Any] = self.task.step_info(self.arm)
        info["is_success"] = float(self.task.success(obs["achieved_goal"], self.goal, info))
        return info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        self.arm.apply(action)
        obs = self._observation()
        info = self._info(obs)
        reward = float(self.compute_reward(obs["achieved_goal"], self.goal, info))
        if self.render_mode == "human":
            self.render()
        return obs, reward, False, False, info

    def render(self) -> np.ndarray | None:
        """An RGB frame (``rgb_array``) or a window (``human``), with MuJoCo's renderer as
        gymnasium's MuJoCo envs use it; without a display set ``MUJOCO_GL=egl``."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            camera = {**DEFAULT_CAMERA, "lookat": np.array(DEFAULT_CAMERA["lookat"])}
            self._renderer = MujocoRenderer(self.arm.model, self.arm.data, camera, *self.size)
        return self._renderer.render(self.render_mode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray | float:
        success = self.task.success(achieved_goal, desired_goal, batched_info(info))
        return success - 1.0

    def get_state(self) -> dict[str, np.ndarray]:
        """Everything needed to continue bit for bit: physics state and goal."""
        return {"physics": self.arm.get_state(), "goal": self.goal.copy()}

    def set_state(self, state: Mapping[str, np.ndarray]) -> None:
        self.arm.set_state(state["physics"])
        self.goal = np.asarray(state["goal"], dtype=np.float64).copy()
        self.arm.show_target(self.goal)

    def physics_seconds(self) -> float:
        """Seconds spent in MuJoCo's stepping since the env was made (for profiling)."""
        return self.arm.physics_seconds

    def poses(self) -> np.ndarray:
        """Body poses of this step, [nbody, 7] float32, for replay in the dashboard."""
        return self.arm.poses()


def batched_info(info: Any) -> dict[str, np.ndarray]:
    """``info`` as one dict of arrays: a dict, a list or object array of per-sample dicts (as
    Stable-Baselines3 passes them), or None."""
    if info is None:
        return {}
    if isinstance(info, Mapping):
        return {k: np.asarray(v) for k, v in info.items()}
    if isinstance(info, np.ndarray) and info.dtype == object:  # SB3's array of info dicts
        info = list(info.ravel())
    if isinstance(info, Sequence) and not isinstance(info, str):
        keys = info[0].keys() if len(info) else ()
        return {k: np.asarray([sample[k] for sample in info]) for k in keys}
    raise TypeError(
        f"info must be a dict, a list or array of dicts, or None, not {type(info).__name__}"
    )


def scripted_controller(env: Any) -> Controller:
    """The scripted controller of a workbench task env's task (through its wrappers)."""
    task_env = env.unwrapped
    if not isinstance(task_env, TaskEnv):
        raise TypeError(f"{env} is not a workbench task env")
    return task_env.task.scripted_controller()

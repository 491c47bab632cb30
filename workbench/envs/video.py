"""MP4 videos of episodes: a gymnasium wrapper that renders every step of an ``rgb_array`` env
and writes one file per episode (imageio with its bundled ffmpeg).

Rendering needs an OpenGL backend; on a machine without a display set ``MUJOCO_GL=egl``
(or ``osmesa``) before starting Python, as for gymnasium's own MuJoCo envs (``workbench
evaluate --video`` sets ``egl`` itself where neither a display nor a backend is set).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from workbench.errors import WorkbenchInputError

GL_PROBE = """
import os, sys
try:
    import mujoco
    context = mujoco.GLContext(16, 16)
    context.make_current()
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
except Exception as error:
    print(f"{type(error).__name__}: {error}".splitlines()[0][:300], file=sys.stderr, flush=True)
    os._exit(1)  # no finalizers: a half-made context raises in them
"""


def prepare_rendering() -> None:
    """Rendering set up for this process and the ones it starts: ``MUJOCO_GL=egl`` where
    neither a display nor a backend is set (read when MuJoCo is first imported), then
    ``check_rendering``."""
    if not {"MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY"} & set(os.environ):
        os.environ["MUJOCO_GL"] = "egl"
    check_rendering()


def check_rendering() -> None:
    """An OpenGL context can be made under this process's ``MUJOCO_GL``, or one line naming
    the backend, the cause and the fix. Probed in a child process, which the failure cannot
    leave in a half-made state."""
    done = subprocess.run(
        [sys.executable, "-c", GL_PROBE], capture_output=True, text=True, timeout=120
    )
    if done.returncode != 0:
        said = [line.strip() for line in done.stderr.splitlines() if line.strip()]
        backend = os.environ.get("MUJOCO_GL", "not set")
        raise WorkbenchInputError(
            f"cannot render a video: no OpenGL context under MUJOCO_GL {backend} "
            f"({said[-1] if said else 'no message'}); without a display use MUJOCO_GL=egl "
            "(or osmesa where libOSMesa is installed)"
        )


def episode_video(folder: Path, prefix: str, episode: int) -> Path:
    """Where ``EpisodeVideos`` writes an env's ``episode``-th episode (from 0)."""
    return folder / f"{prefix}episode-{episode:03d}.mp4"


class EpisodeVideos(gym.Wrapper):
    """Writes ``folder/{prefix}episode-NNN.mp4`` for each episode the env runs."""

    def __init__(self, env: gym.Env, folder: Path, prefix: str = "") -> None:
        if env.render_mode != "rgb_array":
            raise ValueError(f"EpisodeVideos needs render_mode 'rgb_array', not {env.render_mode}")
        super().__init__(env)
        self.folder, self.prefix = Path(folder), prefix
        self.frames: list[np.ndarray] = []
        self.episodes = 0
        self.written: list[Path] = []

    def reset(self, **kwargs: Any):
        self._write()
        result = self.env.reset(**kwargs)
        self.frames = [self._frame()]
        return result

    def _frame(self) -> np.ndarray:
        return np.asarray(self.env.render())

    def step(self, action):
        result = self.env.step(action)
        self.frames.append(self._frame())
        return result

    def close(self) -> None:
        self._write()
        super().close()

    def _write(self) -> None:
        if len(self.frames) < 2:  # a reset without steps (seeding) is no episode
            self.frames = []
            return
        import imageio.v2 as imageio

        self.folder.mkdir(parents=True, exist_ok=True)
        path = episode_video(self.folder, self.prefix, self.episodes)
        fps = self.env.metadata.get("render_fps", 10)
        writer: Any = imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=16)
        with writer:
            for frame in self.frames:
                writer.append_data(frame)
        self.written.append(path)
        self.episodes += 1
        self.frames = []

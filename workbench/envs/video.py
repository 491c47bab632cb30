"""MP4 videos of episodes: a gymnasium wrapper that renders every step of an ``rgb_array`` env
and writes one file per episode (imageio with its bundled ffmpeg).

Rendering needs an OpenGL backend; on a machine without a display set ``MUJOCO_GL=egl``
(or ``osmesa``) before starting Python, as for gymnasium's own MuJoCo envs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np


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
        self.frames = [self.env.render()]
        return result

    def step(self, action):
        result = self.env.step(action)
        self.frames.append(self.env.render())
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
        path = self.folder / f"{self.prefix}episode-{self.episodes:03d}.mp4"
        fps = self.env.metadata.get("render_fps", 10)
        with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=16) as writer:
            for frame in self.frames:
                writer.append_data(frame)
        self.written.append(path)
        self.episodes += 1
        self.frames = []

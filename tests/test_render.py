"""Rendering: a frame of every workbench env with MuJoCo's renderer, and `workbench evaluate
--video` writing MP4s. Both need an OpenGL backend (EGL here, headless); each runs in a fresh
process with MUJOCO_GL=egl, and is skipped, saying why, where no backend works."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.envs.registry import WORKBENCH_ENVS

RENDER = """
import json, sys
import numpy as np
from workbench.envs import make_env
env = make_env(sys.argv[1], render_mode="rgb_array")
env.reset(seed=0)
env.step(env.action_space.sample())
frame = env.render()
print(json.dumps({"shape": list(frame.shape), "std": float(frame.std()),
                  "colours": int(len(np.unique(frame.reshape(-1, 3), axis=0)))}))
env.close()
"""


def _egl(args: list[str]) -> subprocess.CompletedProcess:
    environment = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    return subprocess.run(args, capture_output=True, text=True, env=environment, timeout=300)


@pytest.fixture(scope="module")
def gl_backend() -> None:
    probe = _egl([sys.executable, "-c", "import mujoco; mujoco.GLContext(8, 8).make_current()"])
    if probe.returncode != 0:
        pytest.skip(f"no EGL OpenGL backend: {probe.stderr.strip().splitlines()[-1:]}")


@pytest.mark.parametrize("env_id", list(WORKBENCH_ENVS))
def test_every_env_renders_a_frame_with_content(gl_backend, env_id):
    done = _egl([sys.executable, "-c", RENDER, env_id])
    assert done.returncode == 0, done.stderr
    frame = json.loads(done.stdout.strip().splitlines()[-1])
    assert frame["shape"] == [480, 480, 3]
    assert frame["std"] > 10 and frame["colours"] > 100, "a blank or flat image"


@pytest.mark.slow
def test_evaluate_writes_a_video_per_episode(gl_backend, tmp_path):
    import torch  # noqa: F401  (the policy file is written with torch)

    from workbench.rl.config import TrainConfig
    from workbench.rl.ddpg import DDPGAgent
    from workbench.rl.policy_file import POLICY_FILE, save_policy

    config = TrainConfig()
    agent = DDPGAgent(25, 3, 4, config.network, config.ddpg)
    checkpoint = {"agent": agent.state_dict(), "history": [0.0], "epoch": 1, "env_steps": 800}
    policy = tmp_path / POLICY_FILE
    save_policy(policy, "workbench/PickAndMove-v0", (25, 3, 4), config, checkpoint)
    videos = tmp_path / "videos"
    done = _egl(
        [sys.executable, "-m", "workbench", "--home", str(tmp_path / "home"), "evaluate",
         str(policy), "--episodes", "3", "--video", str(videos), "--json"]
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    files = sorted(videos.glob("*.mp4"))
    assert len(files) == 3 and result["videos"] == [str(f) for f in files], "one per episode"
    import imageio.v2 as imageio

    frames = imageio.mimread(files[0])
    assert len(frames) == 51, "the reset's frame and one per step"


VIDEO_RUN = """
import hashlib, json, torch
from workbench.methods import METHODS
from workbench.rl.config import TrainConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.run_config import TaskRunConfig

def trained(video_every):
    train = TrainConfig(epochs=2, episodes_per_epoch=2, cycles=2, updates_per_cycle=5,
                        eval_episodes=2, video_every=video_every)
    run = TaskRunConfig(env="workbench/PickAndMove-v0", method="her", train=train, seed=1)
    ctx = InMemoryContext()
    METHODS["her"].train(run.method_run(), ctx)
    actor = ctx.checkpoint["agent"]["actor"]
    digest = hashlib.sha256(b"".join(v.numpy().tobytes() for v in actor.values())).hexdigest()
    success = [ctx.metrics[e]["test/success_rate"] for e in sorted(ctx.metrics)]
    return digest, success, {name: len(data) for name, data in ctx.artifacts.items()}

print(json.dumps([trained(None), trained(2)]))
"""


@pytest.mark.slow
def test_video_every_logs_a_video_and_changes_no_result(gl_backend):
    """``train.video_every=2`` over 2 epochs: one MP4, of epoch 2; the run's weights and test
    successes are those of the run without it."""
    done = _egl([sys.executable, "-c", VIDEO_RUN])
    assert done.returncode == 0, done.stderr
    (plain, plain_success, none), (filmed, filmed_success, videos) = json.loads(
        done.stdout.strip().splitlines()[-1]
    )
    assert none == {} and list(videos) == ["videos/epoch0002.mp4"]
    assert videos["videos/epoch0002.mp4"] > 1000, "an MP4 with frames in it"
    assert (filmed, filmed_success) == (plain, plain_success)


def test_the_videos_past_an_evaluations_count_are_the_last_rounds_extra_envs():
    """Two lockstep envs play 3 episodes as two rounds of 2: the fourth, env 1's second, is
    not counted and its video is the one left out."""
    from workbench.rl.vec_env import surplus_videos

    folder = Path("videos")
    assert surplus_videos(folder, 7, 2, 3) == [folder / "seed8-episode-001.mp4"]
    assert surplus_videos(folder, 7, 2, 4) == []
    assert surplus_videos(folder, 0, 4, 1) == [
        folder / f"seed{seed}-episode-000.mp4" for seed in (1, 2, 3)
    ]

"""What the frame does at each epoch's end, as callbacks (Stable-Baselines3's EvalCallback and
CheckpointCallback): the test of the deterministic policy, a video, the best policy so far, and
the epoch's log and checkpoint. ``EpochLoop.learn`` runs them in order; each one's
``state_dict`` goes into the checkpoint and comes back through ``load_state_dict`` on resume.
"""

from __future__ import annotations

import copy
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from workbench.rl.rollouts import rollout_name
from workbench.rl.vec_env import LockstepGoalEnvs

if TYPE_CHECKING:
    import numpy as np

    from workbench.rl.agent import Agent
    from workbench.rl.epoch_loop import EpochLoop

VIDEO_SEED_OFFSET = 200_000


@dataclass
class Progress:
    """How far a run is: what its checkpoint keeps beside the agent and the generators."""

    epoch: int = 0
    """epochs done"""
    env_steps: int = 0
    wall_s: float = 0.0
    history: list[float] = field(default_factory=list)
    """test success after each epoch done"""


@dataclass
class EpochEnd:
    """One epoch's end, as the callbacks see it and fill it in."""

    epoch: int
    """the epoch just trained, from 0"""
    progress: Progress
    test_success: float = math.nan
    """set by ``Evaluation``"""
    metrics: dict[str, float] = field(default_factory=dict)
    """the epoch's log, made by the frame between the two hooks"""


class Callback:
    """A part of each epoch's end. ``on_epoch_end`` runs after the epoch's training rounds,
    before its metrics are made (inside the epoch's time); ``on_epoch_logged`` after."""

    def on_epoch_end(self, loop: EpochLoop, end: EpochEnd) -> None:
        """After the epoch's training rounds."""

    def on_epoch_logged(self, loop: EpochLoop, end: EpochEnd) -> None:
        """After the epoch's metrics are made (``end.metrics``)."""

    def state_dict(self) -> dict[str, Any]:
        """What the checkpoint keeps of this callback (its keys are the checkpoint's)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores ``state_dict``'s keys from a checkpoint (which may lack them)."""


class Evaluation(Callback):
    """The deterministic policy on ``train.eval_episodes`` fresh episodes of the test variant:
    the epoch's test success (appended to the history) and the record of its first episode,
    ``rollouts/epoch<NNNN>_test.npz``."""

    def on_epoch_end(self, loop: EpochLoop, end: EpochEnd) -> None:
        with loop.clock.part("evaluation"):
            success, rollout = loop.evaluate(loop.eval_envs, loop.cfg.eval_episodes)
        with loop.clock.part("checkpoint_logging"):
            loop.ctx.save_arrays(
                f"rollouts/{rollout_name(end.epoch + 1, 'test')}", rollout.arrays()
            )
        end.test_success = success
        end.progress.history.append(success)


class VideoRecorder(Callback):
    """Every ``every`` epochs, one test episode on an env of its own (seeded by the epoch, apart
    from the test envs: the run's results do not change), rendered to
    ``videos/epochNNNN.mp4``."""

    def __init__(self, every: int) -> None:
        self.every = every

    def on_epoch_end(self, loop: EpochLoop, end: EpochEnd) -> None:
        if (end.epoch + 1) % self.every:
            return
        spec = loop.spec
        with loop.clock.part("evaluation"), tempfile.TemporaryDirectory() as folder:
            envs = LockstepGoalEnvs(
                spec.env,
                1,
                spec.seed * 1000 + VIDEO_SEED_OFFSET + end.epoch,
                loop.cfg.episode_length,
                variant="test",
                env_kwargs=spec.env_kwargs,
                video=Path(folder),
            )
            try:
                loop.evaluate(envs, 1)
            finally:
                envs.close()  # writes the episode's file
            (written,) = Path(folder).glob("*.mp4")
            loop.ctx.log_artifact(
                written.rename(written.with_name(f"epoch{end.epoch + 1:04d}.mp4")), "videos"
            )


class BestPolicy(Callback):
    """The policy of the epoch whose test success was the highest (the first of ties), as
    ``TrainedRun.policy_state`` has it: the zoo's ``best_model``, written as
    ``best_policy.pt``."""

    def __init__(self) -> None:
        self.best: dict[str, Any] | None = None

    def on_epoch_end(self, loop: EpochLoop, end: EpochEnd) -> None:
        if self.best is None or end.test_success > max(self.best["history"]):
            self.best = {
                "agent": copy.deepcopy(loop.agent.state_dict()),
                "history": list(end.progress.history),
                "epoch": end.epoch + 1,
                "env_steps": end.progress.env_steps,
            }

    def state_dict(self) -> dict[str, Any]:
        return {"best": self.best}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.best = state.get("best")  # absent from checkpoints made before it was kept


class EpochCheckpoint(Callback):
    """Logs the epoch's metrics and shows its progress, then saves its checkpoint: progress,
    agent, the method's state, every generator, ``keeping``'s states and (as
    ``train.save_buffer`` says) the replay buffer. A kill between the two repeats the epoch,
    whose metrics the context logs once per step."""

    def __init__(self, keeping: list[Callback]) -> None:
        self.keeping = keeping

    def on_epoch_logged(self, loop: EpochLoop, end: EpochEnd) -> None:
        with loop.clock.part("checkpoint_logging"):
            checkpoint = {
                **progress_state(end.progress, loop.agent, loop.envs),
                **loop.state_dict(),
                "rng": rng_states(loop.rng, loop.envs, loop.eval_envs),
            }
            for callback in self.keeping:
                checkpoint.update(callback.state_dict())
            if loop.cfg.save_buffer:
                checkpoint["buffer"] = loop.buffer.state_dict()
            ctx, epochs = loop.ctx, loop.cfg.epochs
            ctx.log_metrics(end.metrics, step=end.epoch + 1)  # epochs count from 1 everywhere
            ctx.progress(epoch=end.epoch + 1, epochs=epochs, success=end.test_success)
            ctx.save_checkpoint(checkpoint)


def progress_state(progress: Progress, agent: Agent, envs: LockstepGoalEnvs) -> dict[str, Any]:
    """The part of a checkpoint every run saves (``restore_progress`` reads it back)."""
    return {
        "dims": list(network_dims(agent, envs)),
        "epoch": progress.epoch,
        "env_steps": progress.env_steps,
        "wall_s": progress.wall_s,
        "history": progress.history,
        "agent": agent.state_dict(),
    }


def network_dims(agent: Agent, envs: LockstepGoalEnvs) -> tuple[int, int, int]:
    """The obs, goal and action sizes of ``agent``'s networks (a checkpoint's and a policy
    file's ``dims``)."""
    return envs.obs_dim, envs.goal_dim, agent.action_dim


def rng_states(
    rng: np.random.Generator, envs: LockstepGoalEnvs, eval_envs: LockstepGoalEnvs
) -> dict[str, Any]:
    """Every generator a run draws from, for its checkpoint."""
    return {
        "torch": torch.get_rng_state(),
        "numpy": rng.bit_generator.state,
        "envs": envs.rng_states(),
        "eval_envs": eval_envs.rng_states(),
    }

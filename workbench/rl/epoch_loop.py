"""The frame every method's training shares (Stable-Baselines3's template method), read top to
bottom in ``EpochLoop.learn``.

An epoch is ``episodes_per_epoch`` episodes of interaction (paper: 16), in rounds of one
lockstep episode per env, its steps spread over ``cycles`` cycles (20): after each cycle's
steps the method runs its update cycle (DDPG + HER: ``updates_per_cycle`` gradient updates, 40,
and one polyak update of the targets). After each epoch the deterministic policy is tested on
``eval_episodes`` fresh episodes (20) and a checkpoint is saved, from which an interrupted run
continues exactly.

The loop owns seeding, the envs, the resume from a checkpoint, the cycle schedule, the time
breakdown, the metrics, the summary, and the replay record of env 0's first training episode
of each epoch (``rollouts/epoch<NNNN>_train.npz``). What each epoch's end does is callbacks
(``workbench.rl.callbacks``): the test and its record, a video, the best policy, the log and
the checkpoint (the replay buffer in it as ``train.save_buffer`` says). A method subclasses it
and supplies its parts: its agent and buffer, how a round of episodes is collected (calling
``step_done`` after each env step), what one update cycle does, how its policy is tested,
and what its checkpoint adds.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from workbench.envs.registry import env_arguments_in_effect
from workbench.rl.callbacks import (
    BestPolicy,
    Callback,
    EpochCheckpoint,
    EpochEnd,
    Evaluation,
    Progress,
    VideoRecorder,
    network_dims,
)
from workbench.rl.part_clock import PartClock
from workbench.rl.rollouts import rollout_name
from workbench.rl.vec_env import LockstepGoalEnvs

if TYPE_CHECKING:
    from workbench.rl.agent import Agent
    from workbench.rl.rollouts import RolloutRecorder
    from workbench.rl.run_spec import RunSpec

EVAL_SEED_OFFSET = 100_000

# parts of the breakdown timed inside others (``PartClock``): the explorer's own time is what
# its ``act`` spends outside the policy, the search and the skills; an env step's Python is
# what it spends outside the physics
PARTS_INSIDE = {
    "act/explore": ("act/policy", "act/search", "act/skills"),
    "env/step": ("env/physics",),
}


class RunContext(Protocol):
    """Where a training run reports and keeps its state (a pipeline ``StageContext`` is one)."""

    def log_metrics(self, metrics: dict[str, float], step: int) -> None: ...

    def log_params(self, params: dict[str, Any]) -> None: ...

    def progress(self, **fields: Any) -> None: ...

    def save_checkpoint(self, state: dict[str, Any]) -> None: ...

    def load_checkpoint(self) -> dict[str, Any] | None: ...

    def save_arrays(self, name: str, arrays: dict[str, np.ndarray]) -> None: ...

    def log_artifact(self, path: Path, folder: str) -> None: ...


class Replay(Protocol):
    """What the loop needs of a method's replay buffer."""

    size: int

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclass
class TrainedRun:
    """What a trainer returns: the summary metrics and the trained agent, with what its
    policy file records beside the weights."""

    summary: dict[str, float]
    agent: Agent
    dims: tuple[int, int, int]
    """obs, goal and action sizes of the agent's networks"""
    history: list[float]
    """test success after each epoch"""
    epochs: int
    env_steps: int
    best: dict[str, Any] | None
    """``policy_state`` of the epoch whose test success was the highest (the first of ties):
    the zoo's ``best_model``, written as ``best_policy.pt`` (None only when resumed from a
    checkpoint made before it was kept)"""

    def policy_state(self) -> dict[str, Any]:
        """The fields ``save_policy`` writes beside the env id, dims and configs."""
        return {
            "agent": self.agent.state_dict(),
            "history": self.history,
            "epoch": self.epochs,
            "env_steps": self.env_steps,
        }


class EpochLoop(ABC):
    """One training run of one method: the frame; a subclass sets ``agent`` and ``buffer``
    in its ``__init__`` (after this one's, which seeds torch and numpy and makes the envs) and
    implements the abstract parts."""

    agent: Agent
    buffer: Replay

    def __init__(self, spec: RunSpec, ctx: RunContext) -> None:
        self.spec, self.ctx, self.cfg = spec, ctx, spec.train
        torch.manual_seed(spec.seed)
        self.rng = np.random.default_rng(spec.seed)
        self.envs, self.eval_envs = run_envs(spec, ctx)
        self.clock = PartClock(inside=PARTS_INSIDE)
        self.rounds, self.steps_per_env, self.cycle_ends = cycle_schedule(
            self.cfg, self.envs.horizon
        )
        self.epoch_steps = self.steps_per_env * len(self.envs)
        """env steps an epoch takes, over every env"""
        self.epoch = 0
        self.step_in_epoch = 0
        self.losses: list[dict[str, float]] = []

    # -- the method's parts -------------------------------------------------------------------

    @abstractmethod
    def collect_round(self, record: bool) -> tuple[np.ndarray, RolloutRecorder | None]:
        """One lockstep episode in every env, stored in the buffer; ``step_done()`` after each
        env step. Returns each env's success at the end and, if ``record``, env 0's record."""

    @abstractmethod
    def update_cycle(self) -> list[dict[str, float]]:
        """The updates at the end of a cycle's steps; their losses."""

    @abstractmethod
    def evaluate(self, envs: LockstepGoalEnvs, episodes: int) -> tuple[float, RolloutRecorder]:
        """Test success of the deterministic policy on ``episodes`` fresh episodes of
        ``envs``, and the record of the first."""

    def explored(self) -> dict[str, float]:
        """What exploration did this epoch, for its log (``explore/*``)."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """What the method's checkpoint adds (beyond agent, buffer, progress and generators)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:  # noqa: B027 (a hook: none by default)
        """Restores what ``state_dict`` added."""

    # -- the frame ----------------------------------------------------------------------------

    def progress(self) -> float:
        """How far the run is through its epochs, in [0, 1] (explorers' schedules read it)."""
        return (self.epoch + self.step_in_epoch / self.steps_per_env) / self.cfg.epochs

    def step_done(self) -> None:
        """Called by ``collect_round`` after each env step: runs the update cycle at a cycle's
        end."""
        self.step_in_epoch += 1
        if self.step_in_epoch in self.cycle_ends:
            self.losses += self.update_cycle()

    def learn(self, callbacks: Sequence[Callback] = ()) -> TrainedRun:
        """Trains the epochs the checkpoint (if any) has not. After each epoch's rounds the
        callbacks run: the test, a video every ``train.video_every`` epochs, the best policy,
        ``callbacks`` (a user's, SB3's way), then the epoch's log and checkpoint."""
        best = BestPolicy()
        video = [VideoRecorder(self.cfg.video_every)] if self.cfg.video_every else []
        kept = [best, *callbacks]
        ends = [Evaluation(), *video, *kept, EpochCheckpoint(kept)]
        progress = self.resume(kept)
        first = progress.epoch
        # a run resumed after its last epoch trains none: its summary reads these
        metrics = {"env_steps": float(progress.env_steps), "time/wall_s": progress.wall_s}
        started = time.perf_counter()
        for epoch in range(first, self.cfg.epochs):
            train_success, train_s = self.train_epoch(epoch, progress, started)
            end = EpochEnd(epoch, progress)
            for callback in ends:
                callback.on_epoch_end(self, end)
            epoch_s = time.perf_counter() - started
            progress.epoch, progress.wall_s = epoch + 1, progress.wall_s + epoch_s
            metrics = end.metrics = self.epoch_log(end, train_success, (train_s, epoch_s))
            if epoch == first:  # before the epochs this process trains, outside their time
                metrics["time/update_compile_s"] = self.agent.compile_seconds
            # the next epoch's time starts here: its breakdown holds this epoch's checkpoint
            started = time.perf_counter()
            for callback in ends:
                callback.on_epoch_logged(self, end)
        self.envs.close()
        self.eval_envs.close()
        history = progress.history
        dims = network_dims(self.agent, self.envs)
        return TrainedRun(
            summarize(history, metrics),
            self.agent,
            dims,
            history,
            self.cfg.epochs,
            progress.env_steps,
            best.best,
        )

    def resume(self, callbacks: Sequence[Callback]) -> Progress:
        """The progress of the run's checkpoint, its agent, buffer, method state, callbacks'
        states and generators restored; a fresh start without one."""
        state = self.ctx.load_checkpoint()
        if state is None:
            return Progress()
        self.agent.load_state_dict(state["agent"])
        if "buffer" in state:
            self.buffer.load_state_dict(state["buffer"])
        self.load_state_dict(state)
        for callback in callbacks:
            callback.load_state_dict(state)
        progress = restore_progress(state, self.rng, self.envs, self.eval_envs)
        check_progress(progress.epoch, self.cfg.epochs, progress.history)
        return progress

    def train_epoch(
        self, epoch: int, progress: Progress, started: float
    ) -> tuple[list[np.ndarray], float]:
        """The epoch's rounds (env 0's first recorded, ``rollouts/epoch<NNNN>_train.npz``):
        each round's success and the seconds since ``started``."""
        self.epoch, self.step_in_epoch, self.losses = epoch, 0, []
        physics_before = self.envs.physics_seconds()
        train_success = []
        for round_index in range(self.rounds):
            success, recorder = self.collect_round(record=round_index == 0)
            train_success.append(success)
            if recorder is not None:
                with self.clock.part("checkpoint_logging"):
                    name = f"rollouts/{rollout_name(epoch + 1, 'train')}"
                    self.ctx.save_arrays(name, recorder.arrays())
        progress.env_steps += self.epoch_steps
        self.clock.add("env/physics", self.envs.physics_seconds() - physics_before)
        return train_success, time.perf_counter() - started

    def epoch_log(
        self, end: EpochEnd, train_success: list[np.ndarray], seconds: tuple[float, float]
    ) -> dict[str, float]:
        """The epoch's metrics (``epoch_metrics``) with its time breakdown."""
        train_s, epoch_s = seconds
        metrics = epoch_metrics(
            end.test_success,
            float(np.mean(np.concatenate(train_success))),
            self.explored(),
            self.losses,
            end.progress.env_steps,
            self.epoch_steps,
            (train_s, epoch_s, end.progress.wall_s),
        )
        metrics.update(self.clock.take(self.epoch_steps, epoch_s))
        return metrics


def run_envs(
    spec: RunSpec, ctx: RunContext | None = None
) -> tuple[LockstepGoalEnvs, LockstepGoalEnvs]:
    """A run's training envs and its evaluation envs (the test variant, seeded apart); the
    env arguments in effect in each, read back from the envs, are logged to ``ctx`` as the
    params ``env_kwargs_in_effect.train`` and ``.test``."""
    cfg = spec.train

    def envs(seed: int, variant: str) -> LockstepGoalEnvs:
        return LockstepGoalEnvs(
            spec.env,
            cfg.n_envs,
            seed,
            cfg.episode_length,
            variant,
            spec.env_kwargs,
            cfg.env_stepping,
        )

    made = envs(spec.seed * 1000, "train"), envs(spec.seed * 1000 + EVAL_SEED_OFFSET, "test")
    if ctx is not None:
        ctx.log_params(
            {
                f"env_kwargs_in_effect.{variant}": env_arguments_in_effect(
                    vector.reference, spec.env_kwargs
                )
                for variant, vector in zip(("train", "test"), made, strict=True)
            }
        )
    return made


def cycle_schedule(cfg: Any, horizon: int) -> tuple[int, int, set[int]]:
    """Rounds of lockstep episodes per epoch, steps per env per epoch, and the steps (counted
    in the epoch) after which a cycle's updates run."""
    rounds = cfg.episodes_per_epoch // cfg.n_envs
    steps_per_env = rounds * horizon
    cycle_ends = set(np.linspace(0, steps_per_env, cfg.cycles + 1).round().astype(int)[1:])
    return rounds, steps_per_env, cycle_ends


def epoch_metrics(
    test_success: float,
    train_success: float,
    explored: dict[str, float],
    losses: list[dict[str, float]],
    env_steps: int,
    epoch_steps: int,
    seconds: tuple[float, float, float],
) -> dict[str, float]:
    """An epoch's log: successes, what the explorer did (``explore/*``), budget, speed, and the
    mean of each loss over the epoch's updates; ``seconds`` are the epoch's training time, its
    whole time and the run's wall time so far."""
    train_s, epoch_s, wall_s = seconds
    return {
        "test/success_rate": test_success,
        "train/success_rate": train_success,
        **explored,
        "env_steps": float(env_steps),
        "time/epoch_s": epoch_s,
        "time/wall_s": wall_s,
        "time/env_steps_per_s": epoch_steps / epoch_s,
        "time/train_env_steps_per_s": epoch_steps / train_s,
        **{
            f"train/{k}": float(np.mean([m[k] for m in losses if k in m]))
            for k in dict.fromkeys(k for m in losses for k in m)
        },
    }


def restore_progress(
    state: dict[str, Any],
    rng: np.random.Generator,
    envs: LockstepGoalEnvs,
    eval_envs: LockstepGoalEnvs,
) -> Progress:
    """Restores the generators of a checkpoint; returns its progress."""
    torch.set_rng_state(state["rng"]["torch"])
    rng.bit_generator.state = state["rng"]["numpy"]
    envs.set_rng_states(state["rng"]["envs"])
    eval_envs.set_rng_states(state["rng"]["eval_envs"])
    return Progress(
        int(state["epoch"]), int(state["env_steps"]), float(state["wall_s"]), list(state["history"])
    )


def check_progress(epoch: int, epochs: int, history: list[float]) -> None:
    """A checkpoint's progress must be one this run can have made: a checkpoint edited (or of
    another run) to claim more epochs than the run has, or a history of another length, would
    publish a run as finished that never trained its epochs."""
    if not 0 <= epoch <= epochs or len(history) != epoch:
        raise ValueError(
            f"the checkpoint claims epoch {epoch} of this {epochs}-epoch run with "
            f"{len(history)} test results: not this run's progress; delete the stage's "
            "checkpoint to train it from the start"
        )


def summarize(history: list[float], last: dict[str, float]) -> dict[str, float]:
    return {
        "final/test_success_rate": history[-1],
        "final/test_success_best": max(history),
        "final/test_success_auc": float(np.mean(history)),
        "final/env_steps": last.get("env_steps", 0.0),
        "final/wall_s": last.get("time/wall_s", 0.0),
    }


__all__ = ["EpochLoop", "RunContext", "TrainedRun", "run_envs"]

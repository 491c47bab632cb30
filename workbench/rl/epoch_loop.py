"""The frame every method's training shares (Stable-Baselines3's template method), read top to
bottom in ``EpochLoop.learn``.

An epoch is ``episodes_per_epoch`` episodes of interaction (paper: 16), in rounds of one
lockstep episode per env, its steps spread over ``cycles`` cycles (20): after each cycle's
steps the method runs its update cycle (DDPG + HER: ``updates_per_cycle`` gradient updates, 40,
and one polyak update of the targets). After each epoch the deterministic policy is tested on
``eval_episodes`` fresh episodes (20) and a checkpoint is saved, from which an interrupted run
continues exactly.

The loop owns seeding, the envs, the checkpoint (restore and save, the replay buffer in it as
``train.save_buffer`` says), the cycle schedule, the time breakdown, evaluation, the metrics,
the summary, and the replay records every method writes (env 0's first training and first
test episode of each epoch, ``rollouts/epoch<NNNN>_{train,test}.npz``). A method subclasses it
and supplies its parts: its agent and buffer, how a round of episodes is collected (calling
``step_done`` after each env step), what one update cycle does, how its policy is tested,
and what its checkpoint adds.
"""

from __future__ import annotations

import copy
import tempfile
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from workbench.envs.registry import env_arguments_in_effect
from workbench.rl.part_clock import PartClock
from workbench.rl.rollouts import rollout_name
from workbench.rl.vec_env import LockstepGoalEnvs

if TYPE_CHECKING:
    from workbench.rl.agent import Agent
    from workbench.rl.rollouts import RolloutRecorder
    from workbench.rl.run_spec import RunSpec

EVAL_SEED_OFFSET = 100_000
VIDEO_SEED_OFFSET = 200_000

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

    def record_video(self, epoch: int) -> None:
        """One test episode on an env of its own (seeded by the epoch, apart from the test
        envs: the run's results do not change), rendered to ``videos/epochNNNN.mp4``."""
        spec = self.spec
        seed = spec.seed * 1000 + VIDEO_SEED_OFFSET + epoch
        with tempfile.TemporaryDirectory() as folder:
            envs = LockstepGoalEnvs(
                spec.env,
                1,
                seed,
                self.cfg.episode_length,
                variant="test",
                env_kwargs=spec.env_kwargs,
                video=Path(folder),
            )
            try:
                self.evaluate(envs, 1)
            finally:
                envs.close()  # writes the episode's file
            (written,) = Path(folder).glob("*.mp4")
            self.ctx.log_artifact(
                written.rename(written.with_name(f"epoch{epoch + 1:04d}.mp4")), "videos"
            )

    def progress(self) -> float:
        """How far the run is through its epochs, in [0, 1] (explorers' schedules read it)."""
        return (self.epoch + self.step_in_epoch / self.steps_per_env) / self.cfg.epochs

    def step_done(self) -> None:
        """Called by ``collect_round`` after each env step: runs the update cycle at a cycle's
        end."""
        self.step_in_epoch += 1
        if self.step_in_epoch in self.cycle_ends:
            self.losses += self.update_cycle()

    def learn(self) -> TrainedRun:
        """Trains the epochs the checkpoint (if any) has not; logs each epoch and saves its
        checkpoint."""
        cfg, ctx, clock, envs = self.cfg, self.ctx, self.clock, self.envs
        start_epoch, env_steps, wall_s = 0, 0, 0.0
        history: list[float] = []
        state = ctx.load_checkpoint()
        best: dict[str, Any] | None = None
        if state is not None:
            best = state.get("best")  # absent from checkpoints made before it was kept
            self.agent.load_state_dict(state["agent"])
            if "buffer" in state:
                self.buffer.load_state_dict(state["buffer"])
            self.load_state_dict(state)
            start_epoch, env_steps, wall_s, history = restore_progress(
                state, self.rng, envs, self.eval_envs
            )
            check_progress(start_epoch, cfg.epochs, history)
        epoch_steps = self.steps_per_env * len(envs)
        # a run resumed after its last epoch trains none: its summary reads these
        metrics: dict[str, float] = {"env_steps": float(env_steps), "time/wall_s": wall_s}
        started = time.perf_counter()
        for epoch in range(start_epoch, cfg.epochs):
            self.epoch, self.step_in_epoch, self.losses = epoch, 0, []
            physics_before = envs.physics_seconds()
            train_success = []
            for round_index in range(self.rounds):
                success, recorder = self.collect_round(record=round_index == 0)
                train_success.append(success)
                if recorder is not None:
                    with clock.part("checkpoint_logging"):
                        ctx.save_arrays(
                            f"rollouts/{rollout_name(epoch + 1, 'train')}", recorder.arrays()
                        )
            env_steps += epoch_steps
            clock.add("env/physics", envs.physics_seconds() - physics_before)
            train_s = time.perf_counter() - started

            with clock.part("evaluation"):
                test_success, test_rollout = self.evaluate(self.eval_envs, cfg.eval_episodes)
            if cfg.video_every is not None and (epoch + 1) % cfg.video_every == 0:
                with clock.part("evaluation"):
                    self.record_video(epoch)
            with clock.part("checkpoint_logging"):
                ctx.save_arrays(
                    f"rollouts/{rollout_name(epoch + 1, 'test')}", test_rollout.arrays()
                )
            if best is None or test_success > max(best["history"]):
                best = {
                    "agent": copy.deepcopy(self.agent.state_dict()),
                    "history": [*history, test_success],
                    "epoch": epoch + 1,
                    "env_steps": env_steps,
                }
            history.append(test_success)
            epoch_s = time.perf_counter() - started
            wall_s += epoch_s
            metrics = epoch_metrics(
                test_success,
                float(np.mean(np.concatenate(train_success))),
                self.explored(),
                self.losses,
                env_steps,
                epoch_steps,
                (train_s, epoch_s, wall_s),
            )
            metrics.update(clock.take(epoch_steps, epoch_s))
            if epoch == start_epoch:  # before the epochs this process trains, outside their time
                metrics["time/update_compile_s"] = self.agent.compile_seconds
            # the next epoch's time starts here: its breakdown holds this epoch's checkpoint
            started = time.perf_counter()
            with clock.part("checkpoint_logging"):
                checkpoint = {
                    **progress_state(epoch, env_steps, wall_s, history, self.agent, envs),
                    **self.state_dict(),
                    "rng": rng_states(self.rng, envs, self.eval_envs),
                    "best": best,
                }
                if cfg.save_buffer:
                    checkpoint["buffer"] = self.buffer.state_dict()
                close_epoch(ctx, epoch, cfg.epochs, metrics, checkpoint)
        envs.close()
        self.eval_envs.close()
        return TrainedRun(
            summarize(history, metrics),
            self.agent,
            network_dims(self.agent, envs),
            history,
            cfg.epochs,
            env_steps,
            best,
        )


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


def progress_state(
    epoch: int,
    env_steps: int,
    wall_s: float,
    history: list[float],
    agent: Agent,
    envs: LockstepGoalEnvs,
) -> dict[str, Any]:
    """The part of a checkpoint every run saves after ``epoch`` (``restore_progress`` reads it
    back)."""
    return {
        "dims": list(network_dims(agent, envs)),
        "epoch": epoch + 1,
        "env_steps": env_steps,
        "wall_s": wall_s,
        "history": history,
        "agent": agent.state_dict(),
    }


def network_dims(agent: Agent, envs: LockstepGoalEnvs) -> tuple[int, int, int]:
    """The obs, goal and action sizes of ``agent``'s networks (a checkpoint's and a policy
    file's ``dims``)."""
    return envs.obs_dim, envs.goal_dim, agent.action_dim


def close_epoch(
    ctx: RunContext, epoch: int, epochs: int, metrics: dict[str, float], checkpoint: dict
) -> None:
    """Logs the epoch's metrics, shows its progress, then saves its checkpoint (a kill between
    the two repeats the epoch, whose metrics the context logs once per step)."""
    ctx.log_metrics(metrics, step=epoch + 1)  # epochs count from 1 everywhere
    ctx.progress(epoch=epoch + 1, epochs=epochs, success=metrics["test/success_rate"])
    ctx.save_checkpoint(checkpoint)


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


def restore_progress(
    state: dict[str, Any],
    rng: np.random.Generator,
    envs: LockstepGoalEnvs,
    eval_envs: LockstepGoalEnvs,
) -> tuple[int, int, float, list[float]]:
    """Restores the generators of a checkpoint; returns its epoch, env steps, wall time and
    test-success history."""
    torch.set_rng_state(state["rng"]["torch"])
    rng.bit_generator.state = state["rng"]["numpy"]
    envs.set_rng_states(state["rng"]["envs"])
    eval_envs.set_rng_states(state["rng"]["eval_envs"])
    return (
        int(state["epoch"]),
        int(state["env_steps"]),
        float(state["wall_s"]),
        list(state["history"]),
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

"""The paper's DDPG + HER training loop, read top to bottom.

An epoch is ``episodes_per_epoch`` episodes of interaction (paper: 16), spread over ``cycles``
cycles (20); each cycle ends with ``updates_per_cycle`` gradient updates (40) and one polyak
update of the targets. With the defaults that is one update per environment step. After each
epoch the deterministic policy is tested on ``eval_episodes`` fresh episodes (20) and a
checkpoint is saved, from which an interrupted run continues exactly.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from workbench.envs.registry import env_arguments_in_effect
from workbench.explore.base import Explorer
from workbench.explore.make import make_explorer
from workbench.rl.config import ImitationConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.her_buffer import Batch, HerReplayBuffer
from workbench.rl.part_clock import PartClock
from workbench.rl.rollouts import POLICY, RolloutRecorder
from workbench.rl.vec_env import LockstepGoalEnvs

if TYPE_CHECKING:
    from workbench.run_config import TaskRunConfig
    from workbench.skills.loaded import SkillLibrary

EVAL_SEED_OFFSET = 100_000


class RunContext(Protocol):
    """Where a training run reports and keeps its state (a pipeline ``StageContext`` is one)."""

    def log_metrics(self, metrics: dict[str, float], step: int) -> None: ...

    def log_params(self, params: dict[str, Any]) -> None: ...

    def progress(self, **fields: Any) -> None: ...

    def save_checkpoint(self, state: dict[str, Any]) -> None: ...

    def load_checkpoint(self) -> dict[str, Any] | None: ...

    def save_arrays(self, name: str, arrays: dict[str, np.ndarray]) -> None: ...


def run_envs(
    run: TaskRunConfig, ctx: RunContext | None = None
) -> tuple[LockstepGoalEnvs, LockstepGoalEnvs]:
    """A run's training envs and its evaluation envs (the test variant, seeded apart); the
    env arguments in effect in each, read back from the envs, are logged to ``ctx`` as the
    params ``env_kwargs_in_effect.train`` and ``.test``."""
    cfg = run.train

    def envs(seed: int, variant: str) -> LockstepGoalEnvs:
        return LockstepGoalEnvs(
            run.env,
            cfg.n_envs,
            seed,
            cfg.episode_length,
            variant,
            run.env_kwargs,
            cfg.env_stepping,
        )

    made = envs(run.seed * 1000, "train"), envs(run.seed * 1000 + EVAL_SEED_OFFSET, "test")
    if ctx is not None:
        ctx.log_params(
            {
                f"env_kwargs_in_effect.{variant}": env_arguments_in_effect(
                    vector.reference, run.env_kwargs
                )
                for variant, vector in zip(("train", "test"), made, strict=True)
            }
        )
    return made


def train(
    run: TaskRunConfig, ctx: RunContext, skills: SkillLibrary | None = None
) -> dict[str, float]:
    """Train one method on one env with one seed; returns the summary metrics. The
    skill-based methods explore with ``skills``."""
    cfg = run.train
    torch.manual_seed(run.seed)
    rng = np.random.default_rng(run.seed)
    envs, eval_envs = run_envs(run, ctx)
    horizon = envs.horizon
    agent = DDPGAgent(envs.obs_dim, envs.goal_dim, envs.action_dim, cfg.network, cfg.ddpg)
    buffer = HerReplayBuffer.for_envs(max(1, cfg.ddpg.buffer_size // horizon), envs, cfg.her)
    explorer = make_explorer(run, envs, agent, rng, skills)

    start_epoch, env_steps, wall_s, history = 0, 0, 0.0, []
    state = ctx.load_checkpoint()
    if state is not None:
        agent.load_state_dict(state["agent"])
        explorer.load_state_dict(state["explorer"])
        if "buffer" in state:
            buffer.load_state_dict(state["buffer"])
        start_epoch, env_steps, wall_s, history = restore_progress(state, rng, envs, eval_envs)

    imitation = run.lookahead.imitation if run.lookahead is not None else None
    rounds, steps_per_env, cycle_ends = cycle_schedule(cfg, horizon)
    clock = PartClock(inside=PARTS_INSIDE)
    explorer.clock = clock
    policy = clock.timed("act/policy", agent.act)
    # a run resumed after its last epoch trains none: its summary reads these
    metrics: dict[str, float] = {"env_steps": float(env_steps), "time/wall_s": wall_s}
    started = time.perf_counter()
    for epoch in range(start_epoch, cfg.epochs):
        physics_before = envs.physics_seconds()
        losses: list[dict[str, float]] = []
        train_success = []
        step_in_epoch = 0
        for round_index in range(rounds):
            episode = _new_episode_arrays(len(envs), horizon, envs)
            with clock.part("env/reset"):
                obs = envs.reset()
            explorer.start_episodes(np.arange(len(envs)))
            _record(episode, 0, obs)
            # the epoch's first episode of env 0 is recorded for replay, no other
            recorder = (
                RolloutRecorder.start(lambda: envs.poses(0), obs["desired_goal"][0])
                if round_index == 0
                else None
            )
            trees: list[tuple[int, object]] = []
            for t in range(horizon):
                progress = (epoch + step_in_epoch / steps_per_env) / cfg.epochs
                with clock.part("act/explore"):
                    actions = explorer.act(obs, policy, progress)
                planned = explorer.take_trees()
                episode["action"][:, t] = actions
                with clock.part("env/step"):
                    obs, success, info = envs.step(actions)
                labels = explorer.labels()
                if recorder is not None:
                    trees += [(t, tree) for env, tree in planned if env == 0]
                    recorder.step(actions[0], success[0], labels[0])
                _record(episode, t + 1, obs)
                episode["marked"][:, t] = [label != POLICY for label in labels]
                for key, values in info.items():
                    episode["info"][key][:, t] = values
                step_in_epoch += 1
                if step_in_epoch in cycle_ends and buffer.size:
                    losses += [
                        update(agent, buffer, cfg.ddpg.batch_size, imitation, rng, clock)
                        for _ in range(cfg.updates_per_cycle)
                    ]
                    with clock.part("update/target"):
                        agent.end_cycle()
            train_success.append(success)
            with clock.part("store"):
                _store(buffer, agent, episode, rng)
            if recorder is not None:
                with clock.part("checkpoint_logging"):
                    ctx.save_arrays(f"rollouts/epoch{epoch:04d}_train.npz", recorder.arrays(trees))
        env_steps += steps_per_env * len(envs)
        clock.add("env/physics", envs.physics_seconds() - physics_before)
        train_s = time.perf_counter() - started

        with clock.part("evaluation"):
            test_success, test_rollout = evaluate(agent, eval_envs, cfg.eval_episodes)
        with clock.part("checkpoint_logging"):
            ctx.save_arrays(f"rollouts/epoch{epoch:04d}_test.npz", test_rollout.arrays())
        history.append(test_success)
        epoch_s = time.perf_counter() - started
        wall_s += epoch_s
        metrics = epoch_metrics(
            test_success,
            float(np.mean(train_success)),
            explorer.metrics(),
            losses,
            env_steps,
            steps_per_env * len(envs),
            (train_s, epoch_s, wall_s),
        )
        metrics.update(clock.take(steps_per_env * len(envs), epoch_s))
        if epoch == start_epoch:  # before the epochs this process trains, outside their time
            metrics["time/update_compile_s"] = agent.compile_seconds
        # the next epoch's time starts here: its breakdown holds this epoch's checkpoint
        started = time.perf_counter()
        with clock.part("checkpoint_logging"):
            checkpoint = {
                **progress_state(epoch, env_steps, wall_s, history, agent, envs),
                "explorer": explorer.state_dict(),
                "rng": rng_states(rng, envs, eval_envs),
            }
            if cfg.save_buffer:
                checkpoint["buffer"] = buffer.state_dict()
            close_epoch(ctx, epoch, cfg.epochs, metrics, checkpoint)
    envs.close()
    eval_envs.close()
    return summarize(history, metrics)


# parts of the breakdown timed inside others (``PartClock``): the explorer's own time is what
# its ``act`` spends outside the policy, the search and the skills; an env step's Python is
# what it spends outside the physics
PARTS_INSIDE = {
    "act/explore": ("act/policy", "act/search", "act/skills"),
    "env/step": ("env/physics",),
}


def update(
    agent: DDPGAgent,
    buffer: HerReplayBuffer,
    batch_size: int,
    imitation: ImitationConfig | None,
    rng: np.random.Generator,
    clock: PartClock,
) -> dict[str, float]:
    """One gradient update on a HER batch (and the imitation term's batch, if any)."""
    with clock.part("her_sampling"):
        batch = buffer.sample(batch_size, rng)
        demos = marked_batch(buffer, imitation, rng)
    with clock.part("update/gradient"):
        return agent.update(batch, demos, imitation)


def marked_batch(
    buffer: HerReplayBuffer, imitation: ImitationConfig | None, rng: np.random.Generator
) -> Batch | None:
    """The skill-executed transitions the imitation term clones, with its goals (or None)."""
    if imitation is None:
        return None
    if imitation.goals == "moved":  # towards where the object ended: HER's 'final', always
        return buffer.sample_marked(imitation.batch_size, rng, 1.0, "final", imitation.moved_m)
    if imitation.goals == "solved":  # towards the goal each solved episode was given
        return buffer.sample_marked(imitation.batch_size, rng, 0.0, solved=True)
    relabel_p = 1.0 if imitation.goals == "achieved" else None
    return buffer.sample_marked(imitation.batch_size, rng, relabel_p)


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
    agent: DDPGAgent,
    envs: LockstepGoalEnvs,
) -> dict[str, Any]:
    """The part of a checkpoint every trainer saves after ``epoch`` (``restore_progress``
    reads it back)."""
    return {
        "dims": [envs.obs_dim, envs.goal_dim, agent.actor.head.out_features],
        "epoch": epoch + 1,
        "env_steps": env_steps,
        "wall_s": wall_s,
        "history": history,
        "agent": agent.state_dict(),
    }


def close_epoch(
    ctx: RunContext, epoch: int, epochs: int, metrics: dict[str, float], checkpoint: dict
) -> None:
    """Logs the epoch's metrics, shows its progress, then saves its checkpoint (a kill between
    the two repeats the epoch, whose metrics the context logs once per step)."""
    ctx.log_metrics(metrics, step=epoch)
    ctx.progress(epoch=epoch + 1, epochs=epochs, success=metrics["test/success_rate"])
    ctx.save_checkpoint(checkpoint)


def cycle_schedule(cfg: Any, horizon: int) -> tuple[int, int, set[int]]:
    """Rounds of lockstep episodes per epoch, steps per env per epoch, and the steps (counted
    in the epoch) after which a cycle's updates run."""
    rounds = cfg.episodes_per_epoch // cfg.n_envs
    steps_per_env = rounds * horizon
    cycle_ends = set(np.linspace(0, steps_per_env, cfg.cycles + 1).round().astype(int)[1:])
    return rounds, steps_per_env, cycle_ends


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


def evaluate(
    agent: DDPGAgent,
    envs: LockstepGoalEnvs,
    episodes: int,
    seen: list[dict[str, np.ndarray]] | None = None,
    explorer: Explorer | None = None,
    starts: np.ndarray | None = None,
) -> tuple[float, RolloutRecorder]:
    """Success rate of the deterministic policy at the last step of fresh episodes, and the
    record of the first one; ``seen``, where given, gets each episode's observations and
    desired goals ([steps + 1, dim] each) and its success after each step ([steps]). With
    ``explorer`` the episodes act as training does, through it (at the end of training's
    schedules). With ``starts`` (``start_seeds``) episode k starts from the env seeded
    ``starts[k]``: a list of starts that is the same for every policy, whatever the envs."""
    successes: list[np.ndarray] = []
    first = None
    for index in range(math.ceil(episodes / len(envs))):
        chunk = None if starts is None else starts[index * len(envs) : (index + 1) * len(envs)]
        obs = envs.reset(None if chunk is None else [int(seed) for seed in chunk])
        observed, solved = [obs], []  # kept for ``seen`` alone
        recording = first is None
        if recording:
            first = RolloutRecorder.start(lambda: envs.poses(0), obs["desired_goal"][0])
        if explorer is not None:
            explorer.start_episodes(np.arange(len(envs)))
        for _ in range(envs.horizon):
            if explorer is None:
                actions = agent.act(obs["observation"], obs["desired_goal"])
            else:
                actions = explorer.act(obs, agent.act, 1.0)
            obs, success, _ = envs.step(actions)
            if seen is not None:
                observed.append(obs)
                solved.append(success)
            if recording:
                first.step(actions[0], success[0])
        successes.append(success)
        if seen is not None:
            seen += _episodes_seen(observed, solved)
    if seen is not None:
        del seen[episodes:]
    return float(np.concatenate(successes)[:episodes].mean()), first


def start_seeds(seed: int, episodes: int, n_envs: int) -> np.ndarray:
    """A seeded list of env seeds, one per episode of ``evaluate`` (rounded up to whole
    rounds of ``n_envs``): a named list of starts."""
    rounds = math.ceil(episodes / n_envs)
    return np.random.default_rng(seed).integers(0, 2**31 - 1, rounds * n_envs)


EPISODE_KEYS = ("observation", "desired_goal")


def _episodes_seen(
    observed: list[dict[str, np.ndarray]], solved: list[np.ndarray]
) -> list[dict[str, np.ndarray]]:
    """Per env of a lockstep episode: its observations and desired goals [steps + 1, dim] and
    its success after each step [steps]."""
    batch = {key: np.stack([obs[key] for obs in observed], axis=1) for key in EPISODE_KEYS}
    batch["success"] = np.stack(solved, axis=1)
    return [{key: values[env] for key, values in batch.items()} for env in range(len(solved[0]))]


def summarize(history: list[float], last: dict[str, float]) -> dict[str, float]:
    return {
        "final/test_success_rate": history[-1],
        "final/test_success_best": max(history),
        "final/test_success_auc": float(np.mean(history)),
        "final/env_steps": last.get("env_steps", 0.0),
        "final/wall_s": last.get("time/wall_s", 0.0),
    }


def _new_episode_arrays(n: int, horizon: int, envs: LockstepGoalEnvs) -> dict[str, np.ndarray]:
    return {
        "observation": np.zeros((n, horizon + 1, envs.obs_dim), np.float32),
        "achieved_goal": np.zeros((n, horizon + 1, envs.goal_dim), np.float32),
        "desired_goal": np.zeros((n, horizon + 1, envs.goal_dim), np.float32),
        "action": np.zeros((n, horizon, envs.action_dim), np.float32),
        "info": {key: np.zeros((n, horizon), np.float32) for key in envs.info_keys},
        "marked": np.zeros((n, horizon), bool),
    }


def _record(episode: dict[str, np.ndarray], t: int, obs: dict[str, np.ndarray]) -> None:
    for key in ("observation", "achieved_goal", "desired_goal"):
        episode[key][:, t] = obs[key]


def _store(
    buffer: HerReplayBuffer,
    agent: DDPGAgent,
    episode: dict[str, np.ndarray],
    rng: np.random.Generator,
) -> None:
    """Add finished episodes to the buffer and update the normalisers with relabelled samples
    of them (as the HER baselines do, so goal statistics cover the relabelled goals)."""
    obs, achieved = episode["observation"], episode["achieved_goal"]
    goal, action = episode["desired_goal"][:, :-1], episode["action"]
    buffer.add_episodes(obs, achieved, goal, action, episode["info"], episode["marked"])
    episodes = np.repeat(np.arange(len(obs)), buffer.horizon)
    samples = buffer.relabel(obs, achieved, goal, action, episode["info"], episodes, rng)
    agent.obs_norm.update(samples.obs)
    agent.goal_norm.update(samples.goal)


__all__ = ["RunContext", "evaluate", "summarize", "train"]

"""Training throughput of our DDPG + HER against Stable-Baselines3's, measured in one process;
and where a profile's own task run spends its time, run as the pipeline runs it
(``bench_budget``).

Both learners get the same env, 3 x 64 networks, batch 128, one gradient update per env step,
'future' relabelling with k = 4, one torch thread, and the same number of env instances: one in
the learner's process, or several, each on a thread or in a process of its own (ours:
``env_stepping``; SB3: ``SubprocVecEnv``), whose physics then steps in parallel. Each is
warmed up for ``warmup_steps`` (buffer filling, first updates) before ``steps`` timed env steps.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import statistics
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from workbench.machine import one_torch_thread
from workbench.methods import train
from workbench.pipeline.profile import PipelineConfig
from workbench.rl.config import EnvStepping, TrainConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.part_clock import MS_PER_STEP
from workbench.run_config import TaskRunConfig
from workbench.skills.loaded import SkillLibrary

UPDATES_PER_CYCLE = 40


def stepping_for(n_envs: int, stepping: EnvStepping) -> EnvStepping:
    """``stepping`` where there is more than one env to step in parallel, else serial."""
    return stepping if n_envs > 1 else "serial"


def ours_steps_per_s(
    env_id: str,
    steps: int,
    n_envs: int = 1,
    horizon: int = 50,
    stepping: EnvStepping = "processes",
) -> float:
    """Env steps per second of our trainer's interaction + update loop (evaluation excluded),
    in the second of two epochs of ``steps`` env steps each."""
    episodes = max(n_envs, steps // horizon // n_envs * n_envs)
    config = TrainConfig(
        epochs=2,
        episodes_per_epoch=episodes,
        cycles=max(1, episodes * horizon // UPDATES_PER_CYCLE),
        updates_per_cycle=UPDATES_PER_CYCLE,
        n_envs=n_envs,
        env_stepping=stepping_for(n_envs, stepping),
        eval_episodes=1,
    )
    config.her.strategy, config.her.replay_k = "future", 4
    context = InMemoryContext()
    train(TaskRunConfig(env=env_id, seed=0, train=config), context)
    return context.metrics[1]["time/train_env_steps_per_s"]


def sb3_steps_per_s(env_id: str, steps: int, warmup_steps: int, n_envs: int = 1) -> float | None:
    """The same measurement for SB3's DDPG + HerReplayBuffer; None if SB3 is not installed."""
    try:
        from stable_baselines3 import DDPG, HerReplayBuffer
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.noise import NormalActionNoise
        from stable_baselines3.common.vec_env import SubprocVecEnv
    except ImportError:
        return None
    import functools

    import numpy as np

    from workbench.envs import make_env

    env: Any
    if n_envs == 1:
        env = make_env(env_id)
    else:
        factory = functools.partial(make_env, env_id)
        env = make_vec_env(factory, n_envs=n_envs, vec_env_cls=SubprocVecEnv)
    model = DDPG(
        "MultiInputPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=1_000_000,
        learning_starts=100,
        batch_size=128,
        tau=0.05,
        gamma=0.98,
        train_freq=1,
        gradient_steps=n_envs,  # a step of the vector env is n_envs env steps
        action_noise=NormalActionNoise(np.zeros(4), 0.2 * np.ones(4)),
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        policy_kwargs={"net_arch": [64, 64, 64]},
        device="cpu",
        seed=0,
    )
    model.learn(total_timesteps=warmup_steps)
    started = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    rate = steps / (time.perf_counter() - started)
    env.close()
    return rate


def bench_train(
    env_ids: list[str],
    steps: int,
    repeats: int = 3,
    n_envs: int = 1,
    stepping: EnvStepping = "processes",
) -> dict[str, Any]:
    """Per env: the median over ``repeats`` alternating measurements of each learner (a shared
    VM's speed drifts by tens of percent within a minute; alternating keeps the ratio fair)."""
    with one_torch_thread():
        results = {}
        for env_id in env_ids:
            ours: list[float] = []
            sb3: list[float | None] = []
            for _ in range(repeats):
                ours.append(ours_steps_per_s(env_id, steps, n_envs, stepping=stepping))
                sb3.append(sb3_steps_per_s(env_id, steps, steps, n_envs))
            row: dict[str, Any] = {
                "n_envs": n_envs,
                "env_stepping": stepping_for(n_envs, stepping),
                "env_steps_per_s": round(statistics.median(ours), 1),
                "env_steps_per_s_all": [round(x, 1) for x in ours],
            }
            measured = [x for x in sb3 if x is not None]  # none where SB3 is not installed
            if measured:
                row["sb3_env_steps_per_s"] = round(statistics.median(measured), 1)
                row["sb3_env_steps_per_s_all"] = [round(x, 1) for x in measured]
                row["ratio"] = round(statistics.median(ours) / statistics.median(measured), 2)
            results[env_id] = row
        return results


class _Measured(Exception):
    """Raised to end a measured run once it has logged the epochs measured."""


def _measured_run(
    run: TaskRunConfig, library: Callable[[], SkillLibrary] | None, epochs: int
) -> list[dict[str, float]]:
    """Each epoch's log of the first ``epochs`` epochs of ``run`` (in a process of its own),
    on the run's own schedules: the run stops there, as if killed."""

    def stop_after(epoch: int, _: dict[str, float]) -> None:  # epochs count from 1
        if epoch >= epochs:
            raise _Measured

    context = InMemoryContext(on_epoch=stop_after)
    with one_torch_thread(), contextlib.suppress(_Measured):
        train(run, context, None if library is None else library())
    return [context.metrics[epoch] for epoch in range(1, epochs + 1)]


def bench_budget(
    config: PipelineConfig,
    env_id: str,
    methods: list[str],
    library: Callable[[], SkillLibrary] | None,
    epochs: int = 1,
) -> dict[str, Any]:
    """Where a profile's task run spends its time: the first ``epochs`` epochs of each
    method's run, run as the pipeline runs them (each in a process of its own, as many side
    by side as the machine has cores, its envs as the profile steps them), broken down per
    part in ms per env step (``PartClock``; the parts add up to the epochs' wall time, the
    unattributed rest is ``other``), and projected to the profile's whole run: its epochs at
    the measured rate, plus the compiling of the update (``ddpg.compile``), once per run.
    An epoch's evaluation counts with it, its checkpoint with the next one (so not in the
    last epoch measured; the context here keeps it in memory, where the pipeline's writes it
    to disk). The first epochs of a look-ahead run hold its highest eps, so its search's
    share is at its largest there. ``library`` loads the skill library in
    each run's process (a picklable callable)."""
    side_by_side = max(1, min(len(methods), os.cpu_count() or 1))
    runs = [config.task_run(env_id, method) for method in methods]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(side_by_side, mp_context=context) as pool:
        futures = [pool.submit(_measured_run, run, library, epochs) for run in runs]
        measured = [future.result() for future in futures]
    rows: dict[str, Any] = {}
    for method, logs in zip(methods, measured, strict=True):
        epoch_steps = np.diff([0.0, *(log["env_steps"] for log in logs)])
        steps, seconds = epoch_steps.sum(), sum(log["time/epoch_s"] for log in logs)
        keys = dict.fromkeys(k for log in logs for k in log if k.startswith(MS_PER_STEP))
        parts = {  # each epoch's ms per step, weighted by its steps
            key.removeprefix(MS_PER_STEP): round(
                float(np.dot([log.get(key, 0.0) for log in logs], epoch_steps) / steps), 3
            )
            for key in keys
        }
        row: dict[str, Any] = {
            "env": env_id,
            "method": method,
            "n_envs": config.train.n_envs,
            "env_stepping": config.train.env_stepping,
            "runs_side_by_side": side_by_side,
            "epochs_measured": epochs,
            "env_steps_measured": int(steps),
            "seconds_per_epoch": round(seconds / epochs, 1),
            "env_steps_per_s": round(steps / seconds, 1),
            "ms_per_step": parts,
            "update_compile_seconds": round(logs[0]["time/update_compile_s"], 1),
            "projected_seconds_per_run": round(
                seconds / epochs * config.train.epochs + logs[0]["time/update_compile_s"], 1
            ),
        }
        if "explore/skill_step_fraction" in logs[-1]:
            row["skill_step_fraction"] = round(
                float(np.mean([log["explore/skill_step_fraction"] for log in logs])), 3
            )
            row["search_ms_per_call"] = round(
                float(np.mean([log["explore/plan_ms"] for log in logs])), 2
            )
        rows[method] = row
    return rows

"""Training throughput of our DDPG + HER against Stable-Baselines3's, measured in one process.

Both learners get the same env, 3 x 64 networks, batch 128, one gradient update per env step,
'future' relabelling with k = 4, one torch thread, and the same number of env instances: one in
the learner's process, or several, each in a process of its own (ours: ``env_processes``;
SB3: ``SubprocVecEnv``), whose physics then steps in parallel. Each is warmed up for
``warmup_steps`` (buffer filling, first updates) before ``steps`` timed env steps.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from workbench.bench.machine import one_torch_thread
from workbench.rl.config import TrainConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.trainer import train
from workbench.run_config import TaskRunConfig

UPDATES_PER_CYCLE = 40


def ours_steps_per_s(env_id: str, steps: int, n_envs: int = 1, horizon: int = 50) -> float:
    """Env steps per second of our trainer's interaction + update loop (evaluation excluded),
    in the second of two epochs of ``steps`` env steps each."""
    episodes = max(n_envs, steps // horizon // n_envs * n_envs)
    config = TrainConfig(
        epochs=2,
        episodes_per_epoch=episodes,
        cycles=max(1, episodes * horizon // UPDATES_PER_CYCLE),
        updates_per_cycle=UPDATES_PER_CYCLE,
        n_envs=n_envs,
        env_processes=n_envs > 1,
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
    env_ids: list[str], steps: int, repeats: int = 3, n_envs: int = 1
) -> dict[str, Any]:
    """Per env: the median over ``repeats`` alternating measurements of each learner (a shared
    VM's speed drifts by tens of percent within a minute; alternating keeps the ratio fair)."""
    with one_torch_thread():
        results = {}
        for env_id in env_ids:
            ours, sb3 = [], []
            for _ in range(repeats):
                ours.append(ours_steps_per_s(env_id, steps, n_envs))
                sb3.append(sb3_steps_per_s(env_id, steps, steps, n_envs))
            row: dict[str, Any] = {
                "n_envs": n_envs,
                "env_steps_per_s": round(statistics.median(ours), 1),
                "env_steps_per_s_all": [round(x, 1) for x in ours],
            }
            if sb3[0] is not None:
                row["sb3_env_steps_per_s"] = round(statistics.median(sb3), 1)
                row["sb3_env_steps_per_s_all"] = [round(x, 1) for x in sb3]
                row["ratio"] = round(statistics.median(ours) / statistics.median(sb3), 2)
            results[env_id] = row
        return results

"""Training throughput of our DDPG + HER against Stable-Baselines3's, measured in one process;
and a profile's own budget on every core (``bench_budget``).

Both learners get the same env, 3 x 64 networks, batch 128, one gradient update per env step,
'future' relabelling with k = 4, one torch thread, and the same number of env instances: one in
the learner's process, or several, each on a thread or in a process of its own (ours:
``env_stepping``; SB3: ``SubprocVecEnv``), whose physics then steps in parallel. Each is
warmed up for ``warmup_steps`` (buffer filling, first updates) before ``steps`` timed env steps.
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Any

import numpy as np

from workbench.bench.env_speed import parallel_physics_rate, rates
from workbench.bench.machine import one_torch_thread
from workbench.pipeline.profile import PipelineConfig
from workbench.rl.config import EnvStepping, TrainConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.trainer import train
from workbench.rl.vec_env import LockstepGoalEnvs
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
            ours, sb3 = [], []
            for _ in range(repeats):
                ours.append(ours_steps_per_s(env_id, steps, n_envs, stepping=stepping))
                sb3.append(sb3_steps_per_s(env_id, steps, steps, n_envs))
            row: dict[str, Any] = {
                "n_envs": n_envs,
                "env_stepping": stepping_for(n_envs, stepping),
                "env_steps_per_s": round(statistics.median(ours), 1),
                "env_steps_per_s_all": [round(x, 1) for x in ours],
            }
            if sb3[0] is not None:
                row["sb3_env_steps_per_s"] = round(statistics.median(sb3), 1)
                row["sb3_env_steps_per_s_all"] = [round(x, 1) for x in sb3]
                row["ratio"] = round(statistics.median(ours) / statistics.median(sb3), 2)
            results[env_id] = row
        return results


PHYSICS_STEPS = 2000


def lockstep_rate(env_id: str, steps: int, n_envs: int, stepping: EnvStepping) -> float:
    """Env steps per second of ``n_envs`` lockstep envs (``stepping``) with random actions
    and nothing else: the most a learner stepping them so can reach."""
    envs = LockstepGoalEnvs(env_id, n_envs, 0, stepping=stepping)
    rng = np.random.default_rng(0)
    envs.reset()
    started, elapsed = time.perf_counter(), 0.0
    for step in range(1, steps // n_envs + 1):
        envs.step(rng.uniform(-1.0, 1.0, (n_envs, envs.action_dim)).astype(np.float32))
        if step % envs.horizon == 0:  # resets are not timed
            elapsed += time.perf_counter() - started
            envs.reset()
            started = time.perf_counter()
    elapsed += time.perf_counter() - started
    envs.close()
    return steps // n_envs * n_envs / elapsed


def bench_budget(
    config: PipelineConfig,
    env_id: str,
    methods: list[str],
    library: SkillLibrary | None,
    n_envs: int | None = None,
    epochs: int = 1,
    stepping: EnvStepping = "threads",
) -> dict[str, Any]:
    """``epochs`` epochs of the profile's task run per method, with ``n_envs`` envs (default:
    the profile's, at least one per core) each on a thread or in a process of its own
    (``stepping``); against three bounds measured in the same run, each one cost closer to the
    learner: the machine's physics limit (one process's bare ``mj_step`` rate on this env
    times the cores the envs can use), what that many threads of bare ``mj_step`` reach at
    once (the cores' own scaling), and what the same lockstep envs reach stepped with random
    actions and no learner (the envs' own Python and their waiting for each other)."""
    cores = os.cpu_count() or 1
    envs = n_envs or max(config.train.n_envs, cores)
    episodes = max(envs, config.train.episodes_per_epoch // envs * envs)
    train_config = config.train.model_copy(
        update={
            "epochs": epochs,
            "n_envs": envs,
            "env_stepping": stepping_for(envs, stepping),
            "episodes_per_epoch": episodes,
        }
    )
    with one_torch_thread():
        limit = rates(env_id, PHYSICS_STEPS)[1] * min(envs, cores)
        together = parallel_physics_rate(env_id, PHYSICS_STEPS, min(envs, cores))
        alone = lockstep_rate(env_id, PHYSICS_STEPS, envs, train_config.env_stepping)
        rows: dict[str, Any] = {}
        for method in methods:
            context = InMemoryContext()
            train(config.task_run(env_id, method, train=train_config), context, library)
            last = context.metrics[epochs - 1]
            steps_per_s = last["time/train_env_steps_per_s"]
            row = {
                "env": env_id,
                "method": method,
                "n_envs": envs,
                "env_stepping": train_config.env_stepping,
                "env_steps_per_epoch": int(last["env_steps"]) // epochs,
                "env_steps_per_s": round(steps_per_s, 1),
                "machine_physics_limit_steps_per_s": round(limit, 1),
                "fraction_of_machine_limit": round(steps_per_s / limit, 3),
                "parallel_physics_steps_per_s": round(together, 1),
                "fraction_of_parallel_physics": round(steps_per_s / together, 3),
                "lockstep_envs_steps_per_s": round(alone, 1),
                "fraction_of_lockstep_envs": round(steps_per_s / alone, 3),
                "seconds_per_epoch": round(last["time/epoch_s"], 1),
            }
            if "explore/plan_s_per_episode" in last:
                train_s = row["env_steps_per_epoch"] / steps_per_s
                planning = last["explore/plan_s_per_episode"] * episodes
                row["planning_share"] = round(planning / train_s, 3)
                row["skill_step_fraction"] = round(last["explore/skill_step_fraction"], 3)
            rows[method] = row
    if "her" in rows and "herlase" in rows:
        ratio = rows["herlase"]["seconds_per_epoch"] / rows["her"]["seconds_per_epoch"]
        rows["herlase"]["epoch_ratio_to_her"] = round(ratio, 2)
    return rows

"""Env stepping speed against the physics limit, and scripted-controller success, per env."""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import mujoco
import numpy as np

from workbench.envs import make_env
from workbench.envs.registry import WORKBENCH_ENVS
from workbench.envs.scripted import scripted_controller

REFERENCE_ENV = "FetchPickAndPlace-v4"
PAPER_SUBSTEPS = 75


def _physics(env: Any) -> tuple[mujoco.MjModel, mujoco.MjData, int]:
    """Model, data and substeps of one of our envs or of a gymnasium-robotics Fetch env."""
    unwrapped = env.unwrapped
    if hasattr(unwrapped, "arm"):
        return unwrapped.arm.model, unwrapped.arm.data, unwrapped.arm.substeps
    return unwrapped.model, unwrapped.data, unwrapped.n_substeps


def stepping_rate(env_id: str, steps: int, seed: int = 0) -> float:
    """Env steps per second of ``env.step`` with random actions (resets not timed)."""
    env = make_env(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    horizon = env.spec.max_episode_steps
    elapsed = 0.0
    for start in range(0, steps, horizon):
        env.reset()
        began = time.perf_counter()
        for action in actions[start : start + horizon]:
            env.step(action)
        elapsed += time.perf_counter() - began
    return steps / elapsed


def physics_limit(env_id: str, physics_steps: int = 20_000) -> float:
    """``mj_step`` calls per second on the env's own model and state, divided by its
    substeps: the most env steps per second any wrapper around this physics could reach."""
    env = make_env(env_id)
    env.reset(seed=0)
    model, data, substeps = _physics(env)
    began = time.perf_counter()
    mujoco.mj_step(model, data, nstep=physics_steps)
    return physics_steps / (time.perf_counter() - began) / substeps


def scripted_success(env_id: str, episodes: int, first_seed: int = 0) -> float:
    env = make_env(env_id, variant="test")
    task_name = WORKBENCH_ENVS[env_id][0]
    controller = scripted_controller(task_name, getattr(env.unwrapped.task, "container", None))
    wins = 0.0
    for seed in range(first_seed, first_seed + episodes):
        obs, _ = env.reset(seed=seed)
        info = {"is_success": 0.0}
        for _ in range(env.spec.max_episode_steps):
            obs, _, _, _, info = env.step(controller(obs))
        wins += info["is_success"]
    return wins / episodes


def _parallel_rate(env_id: str, steps: int, workers: int) -> float:
    with ProcessPoolExecutor(workers) as pool:
        rates = list(pool.map(stepping_rate, [env_id] * workers, [steps] * workers, range(workers)))
    return float(sum(rates))


def _parallel_success(env_id: str, episodes: int, workers: int) -> float:
    shares = np.array_split(np.arange(episodes), workers)
    with ProcessPoolExecutor(workers) as pool:
        results = list(
            pool.map(
                scripted_success,
                [env_id] * workers,
                [len(s) for s in shares],
                [int(s[0]) for s in shares],
            )
        )
    return float(sum(r * len(s) for r, s in zip(results, shares, strict=True)) / episodes)


def bench_envs(env_ids: list[str], steps: int, episodes: int) -> dict[str, Any]:
    workers = os.cpu_count() or 1
    report: dict[str, Any] = {}
    for env_id in env_ids:
        row = {
            "steps_per_s": round(stepping_rate(env_id, steps), 1),
            "physics_limit_steps_per_s": round(physics_limit(env_id), 1),
            "steps_per_s_parallel": round(_parallel_rate(env_id, steps, workers), 1),
        }
        row["fraction_of_limit"] = round(row["steps_per_s"] / row["physics_limit_steps_per_s"], 3)
        if env_id in WORKBENCH_ENVS:
            row["scripted_success"] = _parallel_success(env_id, episodes, workers)
        report[env_id] = row
    substeps = _physics(make_env(REFERENCE_ENV))[2]
    scale = substeps / PAPER_SUBSTEPS
    report["reference"] = {
        "env": REFERENCE_ENV,
        "substeps": substeps,
        "normalised_to_substeps": PAPER_SUBSTEPS,
        "steps_per_s": round(stepping_rate(REFERENCE_ENV, steps) * scale, 1),
        "physics_limit_steps_per_s": round(physics_limit(REFERENCE_ENV) * scale, 1),
    }
    return report

"""Env stepping speed against the physics limit, and scripted-controller success, per env."""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import mujoco
import numpy as np

from workbench.envs import make_env
from workbench.envs.goal_env import scripted_controller
from workbench.envs.registry import WORKBENCH_ENVS, episode_steps

REFERENCE_ENV = "FetchPickAndPlace-v4"
# Fresh worker processes: forking a process that already runs torch's and MLflow's threads can
# hang or crash the child.
_SPAWN = multiprocessing.get_context("spawn")
PAPER_SUBSTEPS = 75


def _physics(env: Any) -> tuple[mujoco.MjModel, mujoco.MjData, int]:
    """Model, data and substeps of one of our envs or of a gymnasium-robotics Fetch env."""
    unwrapped = env.unwrapped
    if hasattr(unwrapped, "arm"):
        return unwrapped.arm.model, unwrapped.arm.data, unwrapped.arm.substeps
    return unwrapped.model, unwrapped.data, unwrapped.n_substeps


STATE = mujoco.mjtState.mjSTATE_INTEGRATION
CONTROLS = (
    mujoco.mjtState.mjSTATE_CTRL
    | mujoco.mjtState.mjSTATE_MOCAP_POS
    | mujoco.mjtState.mjSTATE_MOCAP_QUAT
)


def _get(model: mujoco.MjModel, data: mujoco.MjData, spec: int) -> np.ndarray:
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    return state


def _set(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray, controls: np.ndarray):
    """The physics state before an env step and the controls that step applied."""
    mujoco.mj_setState(model, data, state, STATE)
    mujoco.mj_setState(model, data, controls, CONTROLS)


def rates(env_id: str, steps: int, seed: int = 0, physics: bool = True) -> tuple[float, float]:
    """(env steps/s of ``env.step``, physics limit in env steps/s) on the same workload.

    The env is stepped with random actions (resets not timed). Right after each step, the bare
    ``mj_step`` calls (``substeps`` of them) are timed again from the physics state before that
    step with the controls it applied, and the state after it is restored. Alternating the two
    keeps their ratio fair on a machine whose speed drifts. ``physics=False`` times the env
    alone (the physics limit is then NaN)."""
    env = make_env(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    model, data, substeps = _physics(env)
    horizon = episode_steps(env_id)
    env_time = physics_time = 0.0
    for start in range(0, steps, horizon):
        env.reset()
        for _ in range(min(horizon, steps - start)):
            action = env.action_space.sample()
            before = _get(model, data, STATE)
            began = time.perf_counter()
            env.step(action)
            env_time += time.perf_counter() - began
            if not physics:
                continue
            after, controls = _get(model, data, STATE), _get(model, data, CONTROLS)
            _set(model, data, before, controls)
            began = time.perf_counter()
            mujoco.mj_step(model, data, nstep=substeps)
            physics_time += time.perf_counter() - began
            mujoco.mj_setState(model, data, after, STATE)
            mujoco.mj_forward(model, data)
    return steps / env_time, steps / physics_time if physics else float("nan")


def stepping_rate(env_id: str, steps: int, seed: int = 0) -> float:
    return rates(env_id, steps, seed, physics=False)[0]


def scripted_success(env_id: str, episodes: int, first_seed: int = 0) -> float:
    env = make_env(env_id, variant="test")
    controller = scripted_controller(env)
    wins = 0.0
    for seed in range(first_seed, first_seed + episodes):
        obs, _ = env.reset(seed=seed)
        info = {"is_success": 0.0}
        for _ in range(episode_steps(env_id)):
            obs, _, _, _, info = env.step(controller(obs))
        wins += info["is_success"]
    return wins / episodes


def _parallel_rate(env_id: str, steps: int, workers: int) -> float:
    with ProcessPoolExecutor(workers, mp_context=_SPAWN) as pool:
        measured = pool.map(stepping_rate, [env_id] * workers, [steps] * workers, range(workers))
        return float(sum(measured))


def _parallel_success(env_id: str, episodes: int, workers: int) -> float:
    shares = np.array_split(np.arange(episodes), workers)
    with ProcessPoolExecutor(workers, mp_context=_SPAWN) as pool:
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
        env_rate, limit = rates(env_id, steps)
        row = {
            "steps_per_s": round(env_rate, 1),
            "physics_limit_steps_per_s": round(limit, 1),
            "steps_per_s_parallel": round(_parallel_rate(env_id, steps, workers), 1),
        }
        row["fraction_of_limit"] = round(row["steps_per_s"] / row["physics_limit_steps_per_s"], 3)
        if env_id in WORKBENCH_ENVS:
            row["scripted_success"] = _parallel_success(env_id, episodes, workers)
        report[env_id] = row
    substeps = _physics(make_env(REFERENCE_ENV))[2]
    scale = substeps / PAPER_SUBSTEPS
    reference_rate, reference_limit = rates(REFERENCE_ENV, steps)
    report["reference"] = {
        "env": REFERENCE_ENV,
        "substeps": substeps,
        "normalised_to_substeps": PAPER_SUBSTEPS,
        "steps_per_s": round(reference_rate * scale, 1),
        "physics_limit_steps_per_s": round(reference_limit * scale, 1),
    }
    return report

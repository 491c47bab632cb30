"""Skill outcomes for fitting the coarse dynamics: start state, sub-goal, final state, success.

Start states are resets of the start scenes (Pick and Move, and the grasp and transfer scenes,
whose starts put the gripper at the object and the object in hand), each followed, with
``warmup_probability``, by one run of another skill of the library towards a state-biased
sub-goal, so that the records cover the states a look-ahead search reaches by chaining skills.
From there the recorded skill runs deterministically to termination (sub-goal reached or step
limit) towards a sub-goal sampled from its goal space, uniform or state-biased.

Many scenes are stepped in lockstep, one batched policy call per skill per step. Every record's
scene is reset with a seed drawn from the collection's generator, so a collection checkpointed
between rounds resumes exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

import numpy as np
import torch
from pydantic import AfterValidator, Field, field_validator

from workbench.config import MAX_COUNT, MAX_ENVS, StrictModel
from workbench.envs.registry import WORKBENCH_ENVS, check_env_id, make_env
from workbench.envs.robot import ObservationLayout
from workbench.skills.library import GoalSampling
from workbench.skills.skill import Skill

RECORD_FIELDS = ("start", "subgoal", "final", "success", "steps", "start_env")
DEFAULT_START_ENVS = {
    "workbench/PickAndMove-v0": 0.5,
    "workbench/Grasp-v0": 0.25,
    "workbench/Transfer-v0": 0.25,
}


def _check_start_env(env_id: str) -> str:
    check_env_id(env_id)
    if env_id not in WORKBENCH_ENVS or WORKBENCH_ENVS[env_id][0] == "transit":
        allowed = [e for e, (task, _) in WORKBENCH_ENVS.items() if task != "transit"]
        raise ValueError(
            f"start scene '{env_id}' has no object state; allowed: {', '.join(allowed)}"
        )
    return env_id


class CollectConfig(StrictModel):
    """How many skill outcomes to record, and from which start states."""

    records: int = Field(20_000, ge=1, le=100 * MAX_COUNT, description="records per skill")
    n_envs: int = Field(16, ge=1, le=MAX_ENVS, description="scenes stepped together")
    start_envs: dict[
        Annotated[str, AfterValidator(_check_start_env)], Annotated[float, Field(ge=0, le=1e6)]
    ] = Field(
        default_factory=lambda: dict(DEFAULT_START_ENVS),
        description="start scenes and their weights",
    )
    warmup_probability: float = Field(
        0.5, ge=0, le=1, description="probability of running another skill before the recorded one"
    )
    state_biased_fraction: float = Field(
        0.5, ge=0, le=1, description="fraction of sub-goals sampled state-biased, not uniform"
    )
    checkpoint_every: int = Field(50, ge=1, le=MAX_COUNT, description="rounds between checkpoints")

    @field_validator("start_envs")
    @classmethod
    def _positive_weights(cls, weights: dict[str, float]) -> dict[str, float]:
        if not weights or any(w < 0 for w in weights.values()) or sum(weights.values()) <= 0:
            raise ValueError("start_envs needs at least one scene and non-negative weights")
        return weights


def collect_outcomes(
    skill: Skill,
    library: list[Skill],
    config: CollectConfig,
    seed: int,
    checkpoint: dict[str, Any] | None = None,
    save: Callable[[dict[str, Any]], None] | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, np.ndarray]:
    """``config.records`` outcomes of ``skill``; ``library`` holds the skills used for
    warm-up (the recorded one is left out of them). ``save`` receives a checkpoint every
    ``checkpoint_every`` rounds; passing it back as ``checkpoint`` resumes."""
    env_ids = list(config.start_envs)
    weights = np.array([config.start_envs[e] for e in env_ids], dtype=np.float64)
    scenes = [[make_env(e).unwrapped for e in env_ids] for _ in range(config.n_envs)]
    warmups = [s for s in library if s.name != skill.name]
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    records: dict[str, list[np.ndarray]] = {key: [] for key in RECORD_FIELDS}
    rounds = 0
    if checkpoint is not None:
        rng.bit_generator.state = checkpoint["rng"]
        generator.set_state(checkpoint["generator"])
        records = {key: [checkpoint["records"][key].numpy()] for key in RECORD_FIELDS}
        rounds = int(checkpoint["rounds"])

    def count() -> int:
        return sum(len(chunk) for chunk in records["success"])

    while count() < config.records:
        start_env = rng.choice(len(env_ids), config.n_envs, p=weights / weights.sum())
        envs = [scenes[slot][index] for slot, index in enumerate(start_env)]
        obs = np.stack([env.reset(seed=int(rng.integers(2**31)))[0]["observation"] for env in envs])
        if warmups:
            warm = rng.random(config.n_envs) < config.warmup_probability
            which = rng.integers(len(warmups), size=config.n_envs)
            for index, warmup in enumerate(warmups):
                slots = np.flatnonzero(warm & (which == index))
                goals = _subgoals(warmup, obs[slots], envs, slots, "state_biased", generator)
                obs[slots], _, _ = run_skill(warmup, [envs[s] for s in slots], obs[slots], goals)
        biased = rng.random(config.n_envs) < config.state_biased_fraction
        subgoals = np.zeros((config.n_envs, 3), np.float32)
        modes: tuple[tuple[GoalSampling, np.ndarray], ...] = (
            ("state_biased", np.flatnonzero(biased)),
            ("uniform", np.flatnonzero(~biased)),
        )
        for mode, slots in modes:
            subgoals[slots] = _subgoals(skill, obs[slots], envs, slots, mode, generator)
        final, success, steps = run_skill(skill, envs, obs, subgoals)
        for key, values in zip(
            RECORD_FIELDS, (obs, subgoals, final, success, steps, start_env), strict=True
        ):
            records[key].append(np.asarray(values))
        rounds += 1
        if progress is not None:
            progress(min(count(), config.records))
        if save is not None and rounds % config.checkpoint_every == 0:
            save(
                {
                    "rng": rng.bit_generator.state,
                    "generator": generator.get_state(),
                    "rounds": rounds,
                    "records": {k: torch.as_tensor(np.concatenate(v)) for k, v in records.items()},
                }
            )
    for row in scenes:
        for env in row:
            env.close()
    return {key: np.concatenate(values)[: config.records] for key, values in records.items()}


def _subgoals(
    skill: Skill,
    obs: np.ndarray,
    envs: list[Any],
    slots: np.ndarray,
    mode: GoalSampling,
    generator: torch.Generator,
) -> np.ndarray:
    task_goals = torch.as_tensor(
        np.stack([envs[s].goal for s in slots]) if len(slots) else np.zeros((0, 3))
    )
    goals = skill.spec.sample_goals(
        torch.as_tensor(obs, dtype=torch.float32), task_goals.float(), mode, generator
    )
    return goals.numpy().astype(np.float32)


def run_skill(
    skill: Skill, envs: list[Any], obs: np.ndarray, subgoals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``skill`` deterministically in each env (unwrapped goal envs, one per row of ``obs``)
    until it reaches its sub-goal or its step limit. Returns the final observations, whether the
    sub-goal was reached, and the steps taken."""
    obs = obs.copy()
    steps = np.zeros(len(envs), np.int64)
    running = ~skill.reached(obs, subgoals)
    while running.any():
        slots = np.flatnonzero(running)
        actions = skill.act(obs[slots], subgoals[slots])
        for slot, action in zip(slots, actions, strict=True):
            obs[slot] = envs[slot].step(action)[0]["observation"]
        steps[slots] += 1
        running &= ~skill.terminated(obs, subgoals, steps, np.zeros(len(envs)))
    return obs, skill.reached(obs, subgoals), steps


def summarize_records(records: dict[str, np.ndarray], env_ids: list[str]) -> dict[str, Any]:
    """The dataset manifest's counts."""
    moved = np.linalg.norm(
        records["final"][:, ObservationLayout.OBJECT_POS]
        - records["start"][:, ObservationLayout.OBJECT_POS],
        axis=1,
    )
    return {
        "records": len(records["success"]),
        "success_fraction": float(records["success"].mean()),
        "mean_steps": float(records["steps"].mean()),
        "object_moved_fraction": float((moved > 0.01).mean()),
        "start_env_counts": {
            env: int((records["start_env"] == index).sum()) for index, env in enumerate(env_ids)
        },
    }


__all__ = ["RECORD_FIELDS", "CollectConfig", "collect_outcomes", "run_skill"]

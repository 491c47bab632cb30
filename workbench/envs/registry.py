"""Which goal-env ids the workbench can train on, and making them."""

from __future__ import annotations

import contextlib
import io
from functools import cache

import gymnasium as gym

from workbench.errors import WorkbenchInputError

# gymnasium-robotics' sparse-reward Fetch envs on the maintained MuJoCo bindings (the v1 ids
# need mujoco-py; the Dense ones break the [-1/(1-gamma), 0] target clipping of HER).
STOCK_GOAL_ENVS = ("FetchReach-v4", "FetchPush-v4", "FetchPickAndPlace-v4", "FetchSlide-v4")


@cache
def register_envs() -> None:
    """Register gymnasium-robotics' envs (idempotent)."""
    # Its import prints a notice about the Adroit hand envs, which the workbench does not use.
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)


def goal_env_ids() -> list[str]:
    """Ids of the goal envs the workbench trains on."""
    register_envs()
    return [env_id for env_id in STOCK_GOAL_ENVS if env_id in gym.registry]


def check_env_id(env_id: str) -> str:
    """Pydantic-style check: the id, or ValueError naming the allowed ones."""
    if env_id not in goal_env_ids():
        raise ValueError(f"unknown env id; allowed: {', '.join(goal_env_ids())}")
    return env_id


def make_env(env_id: str, **kwargs: object) -> gym.Env:
    try:
        check_env_id(env_id)
    except ValueError as error:
        raise WorkbenchInputError(f"'{env_id}': {error}") from None
    return gym.make(env_id, **kwargs)

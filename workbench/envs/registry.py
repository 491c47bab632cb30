"""Which goal-env ids the workbench trains on, and making them.

The workbench's own scenes are registered as ``workbench/<Name>-v0``; gymnasium-robotics'
sparse Fetch envs are supported as they are; a plug-in's tasks are added by ``register_task``
(``workbench.plugins``). A task's *test variant* (the start distribution the paper evaluates
on) is the same id made with ``TEST_VARIANTS[id]`` as keyword arguments.
"""

from __future__ import annotations

import re
from functools import cache
from typing import Any

import gymnasium as gym

from workbench.envs.tasks import TASKS, Task, make_task
from workbench.errors import WorkbenchInputError
from workbench.plugins import load_plugins

# gymnasium-robotics' sparse-reward Fetch envs on the maintained MuJoCo bindings (the v1 ids
# need mujoco-py; the Dense ones break the [-1/(1-gamma), 0] target clipping of HER).
STOCK_GOAL_ENVS = ("FetchReach-v4", "FetchPush-v4", "FetchPickAndPlace-v4", "FetchSlide-v4")

# The tables below grow as ``register_task`` adds a task, so they are read where they are used.
WORKBENCH_ENVS: dict[str, tuple[str, int]] = {}
"""id -> (task name, episode steps), from each task class's own registration."""
SKILL_SCENES: list[str] = []
TASK_ENVS: list[str] = []
"""The tasks: the envs a skill-based method can explore (their state is the skills')."""
TEST_VARIANTS: dict[str, dict[str, object]] = {}
"""Training starts half of the episodes with the object in hand (the authors' code); the test
variant of a task whose class says so does not."""
ENV_ID = re.compile(r"[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+-v[0-9]+")


def register_task(task: type[Task], name: str | None = None) -> None:
    """Add a task class under its ``env_id`` (``<namespace>/<Name>-v<N>``, gymnasium's form)
    and ``name`` (default: the class name), as a scene the skills were trained on or as a task
    a skill-based method explores: its start and goal settings are its class's fields, its test
    variant ``test_variant``, and every skill set runs on it (docs/extending.md)."""
    name = name or task.__name__
    env_id = getattr(task, "env_id", None)
    if not isinstance(env_id, str) or not ENV_ID.fullmatch(env_id):
        raise WorkbenchInputError(
            f"task {task.__name__}: env_id {env_id!r} must be '<namespace>/<Name>-v<N>'"
        )
    known = TASKS.get(name)
    if (known is not None and known is not task) or (
        env_id in WORKBENCH_ENVS and WORKBENCH_ENVS[env_id][0] != name
    ):
        raise WorkbenchInputError(f"task '{name}' ({env_id}) is registered already")
    TASKS[name] = task
    WORKBENCH_ENVS[env_id] = (name, task.episode_steps)
    table = SKILL_SCENES if task.skill_scene else TASK_ENVS
    if env_id not in table:
        table.append(env_id)
    if task.test_variant:
        TEST_VARIANTS[env_id] = dict(task.test_variant)
    if register_envs.cache_info().currsize:  # gymnasium holds the others already
        _register_with_gymnasium(env_id)


def _register_with_gymnasium(env_id: str) -> None:
    if env_id not in gym.registry:
        task, steps = WORKBENCH_ENVS[env_id]
        gym.register(
            env_id,
            entry_point="workbench.envs.goal_env:TaskEnv",
            max_episode_steps=steps,
            kwargs={"task": task},
        )


@cache
def register_envs() -> None:
    """Register gymnasium-robotics' envs and the workbench's (idempotent)."""
    import gymnasium_robotics  # imported quietly by workbench.envs

    gym.register_envs(gymnasium_robotics)
    for env_id in WORKBENCH_ENVS:
        _register_with_gymnasium(env_id)


def _register_tasks() -> None:
    """The workbench's own tasks, then the plug-ins'."""
    for name, task in list(TASKS.items()):
        register_task(task, name)
    load_plugins("task", WORKBENCH_ENVS.__contains__)


_register_tasks()


def episode_steps(env_id: str) -> int:
    """The registered time limit of a goal env's episodes."""
    register_envs()
    steps = gym.spec(env_id).max_episode_steps
    assert steps is not None, f"{env_id} is registered without a time limit"
    return steps


def goal_env_ids() -> list[str]:
    """Ids of the goal envs the workbench trains on."""
    register_envs()
    return [*WORKBENCH_ENVS, *(e for e in STOCK_GOAL_ENVS if e in gym.registry)]


def check_env_id(env_id: str) -> str:
    """Pydantic-style check: the id, or ValueError naming the allowed ones."""
    if env_id not in goal_env_ids():
        raise ValueError(f"unknown env id; allowed: {', '.join(goal_env_ids())}")
    return env_id


# Task fields that are not a start or goal distribution's: the scene and the spaces are the
# task's own, the episode length is the registration's (train.episode_length changes it).
FIXED_FIELDS = ("episode_steps", "scene", "action_dim", "reward_info_keys", "container")


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Pydantic-style check of keyword arguments for ``gym.make(env_id, ...)``: a workbench
    task takes the fields of its start and goal distributions (checked without building the
    scene), a stock env whatever its constructor takes (checked by making it once)."""
    if not env_kwargs:
        return env_kwargs
    if env_id in WORKBENCH_ENVS:
        from dataclasses import fields

        task = WORKBENCH_ENVS[env_id][0]
        allowed = [f.name for f in fields(TASKS[task]) if f.init and f.name not in FIXED_FIELDS]
        unknown = sorted(set(env_kwargs) - set(allowed))
        if unknown:
            raise ValueError(
                f"env_kwargs: {env_id} takes no argument {', '.join(map(repr, unknown))}; "
                f"allowed: {', '.join(allowed)}"
            )
        try:
            make_task(task, **env_kwargs)
        except (WorkbenchInputError, TypeError, ValueError) as error:
            raise ValueError(f"env_kwargs of {env_id}: {error}") from None
        return env_kwargs
    try:
        gym.make(env_id, **env_kwargs).close()
    except Exception as error:  # the constructor's own complaint, whatever its type
        raise ValueError(f"env_kwargs of {env_id}: {error}") from None
    return env_kwargs


VARIANTS = ("train", "test")


def variant_env_kwargs(
    env_id: str, variant: str, kwargs: dict[str, Any], force: bool = False
) -> dict[str, Any]:
    """The arguments in effect for ``variant``: the test variant's own arguments apply over
    ``kwargs``, so a user argument it would override is an input error naming the key, the
    value asked for and the variant's, unless ``force`` (then the user's value applies)."""
    if variant not in VARIANTS:
        raise WorkbenchInputError(f"unknown variant '{variant}'; allowed: {', '.join(VARIANTS)}")
    fixed = TEST_VARIANTS.get(env_id, {}) if variant == "test" else {}
    if force:
        return {**fixed, **kwargs}
    for key, value in fixed.items():
        if key in kwargs and kwargs[key] != value:
            raise WorkbenchInputError(
                f"--env-kwarg {key}={kwargs[key]} conflicts with the test variant of {env_id}, "
                f"which sets {key}={value}; use --variant train to apply your arguments alone, "
                "or --force to apply yours over the variant's"
            )
    return {**kwargs, **fixed}


def env_arguments_in_effect(env: gym.Env, asked: dict[str, Any]) -> dict[str, Any]:
    """The arguments ``asked`` for and those of the env's test variant, with the values the
    made env holds (a workbench task's fields; a stock env's attributes where it has them),
    read back rather than taken from the request."""
    holder = getattr(env.unwrapped, "task", env.unwrapped)
    variant = TEST_VARIANTS.get(env.spec.id, {}) if env.spec is not None else {}
    keys = sorted({*asked, *variant})
    return {**asked, **{key: getattr(holder, key) for key in keys if hasattr(holder, key)}}


def make_env(env_id: str, variant: str = "train", **kwargs: Any) -> gym.Env:
    """An env by id with ``kwargs`` for ``gym.make``; ``variant='test'`` applies the id's
    test-variant arguments over them, so evaluation keeps the paper's start distribution."""
    try:
        check_env_id(env_id)
    except ValueError as error:
        raise WorkbenchInputError(f"'{env_id}': {error}") from None
    if variant == "test":
        kwargs = {**kwargs, **TEST_VARIANTS.get(env_id, {})}
    return gym.make(env_id, **kwargs)

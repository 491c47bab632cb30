"""Goal environments: the workbench's Fetch scenes (``workbench/*-v0``) and gymnasium-robotics'
sparse Fetch envs. Importing this package registers them with gymnasium."""

import contextlib
import io

# gymnasium-robotics prints a notice about its Adroit hand envs (unused here) when imported.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401

from workbench.envs.registry import goal_env_ids, make_env, register_envs

register_envs()

__all__ = ["goal_env_ids", "make_env", "register_envs"]

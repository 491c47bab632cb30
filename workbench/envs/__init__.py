"""Goal environments: the stock Fetch envs of gymnasium-robotics, registered for gymnasium."""

from workbench.envs.registry import goal_env_ids, make_env, register_envs

__all__ = ["goal_env_ids", "make_env", "register_envs"]

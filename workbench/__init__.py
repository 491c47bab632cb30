"""workbench: look-ahead exploration over learned skill dynamics, as a research workbench."""

from typing import Any

__version__ = "0.2.0.dev0"
__all__ = ["__version__", "load_policy", "register_method", "register_task"]


def __getattr__(name: str) -> Any:
    """``workbench.load_policy``, ``register_method`` and ``register_task``, imported on first
    use: ``import workbench`` (and the CLI) stays free of torch and MuJoCo."""
    if name == "load_policy":
        from workbench.rl.policy_file import load_policy

        return load_policy
    if name == "register_method":
        from workbench.methods import register_method

        return register_method
    if name == "register_task":
        from workbench.envs.registry import register_task

        return register_task
    raise AttributeError(f"module 'workbench' has no attribute {name!r}")

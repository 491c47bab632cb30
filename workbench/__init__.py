"""workbench: look-ahead exploration over learned skill dynamics, as a research workbench."""

from typing import Any

__version__ = "0.2.0.dev0"
__all__ = ["__version__", "load_policy"]


def __getattr__(name: str) -> Any:
    """``workbench.load_policy``, imported on first use: ``import workbench`` (and the CLI)
    stays free of torch and MuJoCo."""
    if name == "load_policy":
        from workbench.rl.policy_file import load_policy

        return load_policy
    raise AttributeError(f"module 'workbench' has no attribute {name!r}")

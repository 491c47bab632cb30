"""Exploration strategies behind one interface (see ``base.Explorer``)."""

from __future__ import annotations

import numpy as np

from workbench.explore.action_noise import ActionNoiseExplorer
from workbench.explore.base import Explorer, Policy
from workbench.rl.config import TrainConfig


def make_explorer(
    method: str, config: TrainConfig, action_dim: int, rng: np.random.Generator
) -> Explorer:
    """The explorer of a method (the methods' names are those of the pipeline config)."""
    if method == "her":
        return ActionNoiseExplorer(config.noise, action_dim, rng)
    raise ValueError(f"method '{method}' has no explorer")


__all__ = ["ActionNoiseExplorer", "Explorer", "Policy", "make_explorer"]

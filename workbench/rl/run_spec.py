"""What the learner's frame reads of a run: its env, seed and train section. ``workbench.rl``
takes this, not the run schema above it (``TaskRunConfig.method_run`` makes one), so the
learner names no method and no method's config."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from workbench.rl.config import TrainConfig


@dataclass(frozen=True)
class RunSpec:
    """One training run as the frame (``EpochLoop``) trains it."""

    env: str
    """goal-env id"""
    seed: int
    """seeds torch, numpy and the envs"""
    train: TrainConfig
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """keyword arguments of gym.make for the task (the test variant's apply over them)"""

"""``her_random_plugin/PickAndMoveHigh-v0``: Pick and Move with its targets 10-30 cm above the
table (the paper's task: up to 20 cm). Its scene, success test and skills are Pick and Move's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from workbench import register_task
from workbench.envs.tasks import PickAndMove


@dataclass
class PickAndMoveHigh(PickAndMove):
    """Reach the object, grasp it, lift it to a target higher than Pick and Move's."""

    env_id: ClassVar[str] = "her_random_plugin/PickAndMoveHigh-v0"

    target_height: tuple[float, float] = (0.10, 0.30)


def register() -> None:
    """The entry point ``her_random_plugin/PickAndMoveHigh-v0``: one registration."""
    register_task(PickAndMoveHigh)

"""Rollout records for replay: body poses per step, actions, success, and who acted.

Each epoch the trainer records env 0's first training episode (with the explorer's labels of
what drove each step, and the search trees planned in it) and env 0's first test episode, as
npz files under the run's ``rollouts/`` artifacts (numeric and string arrays only, readable
without pickle). Envs without body poses (the stock Fetch envs) record no poses.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

POLICY = "policy"
ROLLOUT_NAME = re.compile(r"epoch(\d{4})_(train|test)\.npz")


def rollout_name(epoch: int, kind: str) -> str:
    """The file of epoch ``epoch``'s (counted from 1) ``kind`` (train, test) record."""
    return f"epoch{epoch:04d}_{kind}.npz"


def rollout_epochs(names: Iterable[str]) -> dict[int, int]:
    """Epoch (counted from 1) -> the number its files of ``names`` (a run's rollouts) carry:
    the same number, but for runs made before epochs were counted from 1 everywhere
    (CHANGELOG, 2026-12-22), which named their first epoch's files ``epoch0000``."""
    numbers = sorted({int(m.group(1)) for name in names if (m := ROLLOUT_NAME.fullmatch(name))})
    shift = 1 if numbers and numbers[0] == 0 else 0
    return {number + shift: number for number in numbers}


@dataclass
class RolloutRecorder:
    """Collects one env's episode, step by step; ``read_poses`` gives the env's body poses
    (None for envs without them)."""

    read_poses: Callable[[], np.ndarray | None]
    goal: np.ndarray
    poses: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    success: list[float] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    trees: list[tuple[int, Any]] = field(default_factory=list)
    """(step, SearchTree) pairs of the searches planned in the episode"""

    @classmethod
    def start(
        cls, read_poses: Callable[[], np.ndarray | None], goal: np.ndarray
    ) -> RolloutRecorder:
        recorder = cls(read_poses, np.asarray(goal, np.float32))
        recorder._pose()
        return recorder

    def _pose(self) -> None:
        poses = self.read_poses()
        if poses is not None:
            self.poses.append(poses)

    def step(self, action: np.ndarray, success: float, label: str = POLICY) -> None:
        self.actions.append(np.asarray(action, np.float32))
        self.success.append(float(success))
        self.labels.append(label)
        self._pose()

    def arrays(self) -> dict[str, np.ndarray]:
        """The record; its trees stored as ``tree<i>_<field>``."""
        out = {
            "goal": self.goal,
            "actions": np.stack(self.actions),
            "success": np.asarray(self.success, np.float32),
            "labels": np.asarray(self.labels),
        }
        if self.poses:
            out["poses"] = np.stack(self.poses)
        for index, (step, tree) in enumerate(self.trees):
            out[f"tree{index}_step"] = np.asarray(step)
            for key, value in tree.to_arrays().items():
                out[f"tree{index}_{key}"] = np.asarray(value)
        return out


def trees_of(arrays: dict[str, np.ndarray]) -> list[tuple[int, dict[str, np.ndarray]]]:
    """The (step, tree arrays) pairs of a record, in order."""
    count = len({key.split("_")[0] for key in arrays if key.startswith("tree")})
    result = []
    for index in range(count):
        prefix = f"tree{index}_"
        fields = {k.removeprefix(prefix): v for k, v in arrays.items() if k.startswith(prefix)}
        result.append((int(fields.pop("step")), fields))
    return result

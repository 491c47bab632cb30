"""The record of one look-ahead search: every node, pruned or not, and the path chosen."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class SearchTree:
    """Node 0 is the root (the real state); node i > 0 was reached from ``parent[i]`` by skill
    ``skill[i]`` (an index into ``skill_names``) towards ``subgoal[i]``.

    ``state`` is the real (root) or predicted state, ``success_prob`` u and ``q`` the skill
    critic's edge value of the node's edge, ``value`` the weighted sum of edge values from the
    root (a pruned node has u alone: its ``state``, ``q`` and ``value`` are NaN, T and the
    critic being asked only about the kept children), ``utility`` the leaf utility (value plus
    the weighted final reward; NaN where the node is not a leaf). ``path`` lists the chosen
    path's nodes from the first skill to its leaf; it is empty when every child of the root
    was pruned.
    """

    skill_names: tuple[str, ...]
    goal: np.ndarray
    skill: np.ndarray
    subgoal: np.ndarray
    state: np.ndarray
    success_prob: np.ndarray
    q: np.ndarray
    value: np.ndarray
    utility: np.ndarray
    parent: np.ndarray
    depth: np.ndarray
    pruned: np.ndarray
    path: np.ndarray

    def __len__(self) -> int:
        return len(self.parent)

    @property
    def first_step(self) -> tuple[str, np.ndarray, np.ndarray] | None:
        """(skill name, sub-goal, predicted final state) of the chosen path's first node."""
        if not len(self.path):
            return None
        node = int(self.path[0])
        return self.skill_names[self.skill[node]], self.subgoal[node], self.state[node]

    def edges(self) -> np.ndarray:
        """``[n - 1, 2]`` (parent, child) pairs."""
        children = np.arange(1, len(self))
        return np.stack([self.parent[1:], children], axis=1)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The tree as plain arrays (for npz files and the dashboard)."""
        return {
            "skill_names": np.array(self.skill_names),
            "goal": self.goal,
            **{
                key: getattr(self, key)
                for key in (
                    "skill",
                    "subgoal",
                    "state",
                    "success_prob",
                    "q",
                    "value",
                    "utility",
                    "parent",
                    "depth",
                    "pruned",
                    "path",
                )
            },
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> SearchTree:
        fields: dict[str, Any] = {key: np.asarray(value) for key, value in arrays.items()}
        fields["skill_names"] = tuple(str(name) for name in fields["skill_names"])
        return cls(**fields)

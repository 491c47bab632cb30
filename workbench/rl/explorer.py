"""The exploration interface: what the step trainer (``workbench.rl.trainer``) asks of every
exploration strategy.

The trainer steps several envs together; at each step it hands the explorer the batch of goal
observations and the current deterministic policy, and executes the actions it returns. The
trainer never knows which strategy it runs: action noise (HER), parameter noise or look-ahead
search over skills (HERLASE) plug in here, each a subclass of ``Explorer`` in its method's
folder (``workbench/methods/<name>/explorer.py``), built by the builder its ``MethodSpec``
registers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from workbench.rl.part_clock import PartClock
from workbench.rl.rollouts import POLICY

RANDOM_RATE = "explore/random_rate"  # the fraction of executed actions drawn uniformly

Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Deterministic policy: (observations [n, obs_dim], goals [n, goal_dim]) -> actions in [-1, 1]."""


class PlannedTree(Protocol):
    """A search tree an explorer planned (``workbench.search.tree.SearchTree``), as the
    rollout record stores it."""

    def to_arrays(self) -> dict[str, np.ndarray]: ...


class Explorer:
    """An exploration strategy. Subclasses implement ``act`` and ``metrics``; the defaults
    suit a strategy that holds nothing across steps and plans nothing."""

    last_batch = 0
    """Envs in the last ``act`` call (what the default ``labels`` labels)."""

    clock = PartClock()
    """Where the explorer times its own parts (``act/search``, ``act/skills``); the trainer
    gives it the run's."""

    def start_episodes(self, env_indices: np.ndarray) -> None:
        """Episodes begin in these envs (a skill held from a previous episode is dropped)."""

    def act(
        self, observations: dict[str, np.ndarray], policy: Policy, progress: float
    ) -> np.ndarray:
        """Actions [n_envs, action_dim] in [-1, 1] for the batch of goal observations.

        ``progress`` is the fraction of training done, for schedules.
        """
        raise NotImplementedError

    def metrics(self) -> dict[str, float]:
        """What the explorer did since the last call, for the epoch's log (``explore/*``):
        at least ``explore/random_rate`` (``RANDOM_RATE``), the fraction of the executed
        actions drawn uniformly at random."""
        raise NotImplementedError

    def labels(self) -> list[str]:
        """What chose each env's last action: ``"policy"`` or the name of a skill."""
        return [POLICY] * self.last_batch

    def take_trees(self) -> Sequence[tuple[int, PlannedTree]]:
        """(env, tree) of the searches run since the last call (none for most)."""
        return []

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint keeps to resume exactly (nothing for most)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores ``state_dict``'s state."""

"""Hindsight experience replay: a buffer of whole episodes, relabelled when sampled.

An episode of T steps is stored as observations and achieved goals at t = 0..T, desired goals
and actions at t = 0..T-1. A sampled transition (episode e, step t) keeps its desired goal
with probability 1 / (1 + replay_k); otherwise the goal is replaced by an achieved goal of the
same episode: at a uniformly chosen later step t' in (t, T] for ``future``, at T for ``final``.
Rewards are recomputed for every sample with the env's vectorised ``compute_reward``; envs
whose success test needs more than the goal (contact, say) name per-step ``info_keys``, which
are stored with each step and passed back to it.

Each step may also be *marked* (the look-ahead's skills chose its action): ``sample_marked``
draws relabelled transitions from the marked steps alone (or from every step of the solved
episodes), for an imitation loss on them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from workbench.rl.config import HERConfig

RewardFn = Callable[[np.ndarray, np.ndarray, dict[str, np.ndarray]], np.ndarray]


@dataclass
class Batch:
    obs: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray


class EpisodeShapes(Protocol):
    """What a buffer needs to know of the envs whose episodes it stores."""

    horizon: int
    obs_dim: int
    goal_dim: int
    action_dim: int
    info_keys: tuple[str, ...]

    def compute_reward(
        self, achieved: np.ndarray, goal: np.ndarray, info: dict[str, np.ndarray]
    ) -> np.ndarray: ...


class HerReplayBuffer:
    def __init__(
        self,
        capacity_episodes: int,
        horizon: int,
        obs_dim: int,
        goal_dim: int,
        action_dim: int,
        reward_fn: RewardFn,
        strategy: str = "final",
        replay_k: int = 1,
        info_keys: tuple[str, ...] = (),
    ) -> None:
        self.capacity = capacity_episodes
        self.horizon = horizon
        self.reward_fn = reward_fn
        self.strategy = strategy
        self.relabel_p = 0.0 if strategy == "none" else 1.0 - 1.0 / (1.0 + replay_k)
        self.obs = np.zeros((capacity_episodes, horizon + 1, obs_dim), np.float32)
        self.achieved = np.zeros((capacity_episodes, horizon + 1, goal_dim), np.float32)
        self.goal = np.zeros((capacity_episodes, horizon, goal_dim), np.float32)
        self.action = np.zeros((capacity_episodes, horizon, action_dim), np.float32)
        self.info = {key: np.zeros((capacity_episodes, horizon), np.float32) for key in info_keys}
        self.marked = np.zeros((capacity_episodes, horizon), bool)
        # flat indices of the marked steps, kept until the marks change
        self._marked_steps: np.ndarray | None = None
        self.size = 0
        self.next_slot = 0

    @classmethod
    def for_envs(
        cls, capacity_episodes: int, envs: EpisodeShapes, her: HERConfig
    ) -> HerReplayBuffer:
        """A buffer for the episodes of ``envs``, relabelled as ``her`` says."""
        return cls(
            capacity_episodes,
            envs.horizon,
            envs.obs_dim,
            envs.goal_dim,
            envs.action_dim,
            envs.compute_reward,
            her.strategy,
            her.replay_k,
            envs.info_keys,
        )

    def add_episodes(
        self,
        obs: np.ndarray,
        achieved: np.ndarray,
        goal: np.ndarray,
        action: np.ndarray,
        info: dict[str, np.ndarray] | None = None,
        marked: np.ndarray | None = None,
    ) -> None:
        """Episodes as arrays of shape [n, T+1, .] (obs, achieved), [n, T, .] (goal, action)
        and [n, T] (each info key, as seen after step t; ``marked``, the marked steps); the
        oldest ones are overwritten when full."""
        slots = (self.next_slot + np.arange(len(obs))) % self.capacity
        self.obs[slots], self.achieved[slots] = obs, achieved
        self.goal[slots], self.action[slots] = goal, action
        for key, values in self.info.items():
            values[slots] = (info or {})[key]
        self.marked[slots] = False if marked is None else marked
        self._marked_steps = None
        self.next_slot = int(slots[-1] + 1) % self.capacity
        self.size = min(self.size + len(obs), self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        episodes = rng.integers(0, self.size, batch_size)
        return self.relabel(
            self.obs, self.achieved, self.goal, self.action, self.info, episodes, rng
        )

    def sample_marked(self, batch_size: int, rng: np.random.Generator) -> Batch | None:
        """Transitions drawn uniformly from the marked steps, relabelled as ``sample``'s are;
        None while none is marked."""
        if self._marked_steps is None:  # once per change of the marks, not per update
            self._marked_steps = np.flatnonzero(self.marked[: self.size])
        flat = self._marked_steps
        if not len(flat):
            return None
        episodes, steps = np.divmod(flat[rng.integers(0, len(flat), batch_size)], self.horizon)
        return self.relabel(
            self.obs, self.achieved, self.goal, self.action, self.info, episodes, rng, steps
        )

    def solved_episodes(self) -> np.ndarray:
        """Whether each stored episode's last step reached its desired goal [size]."""
        n = self.size
        info = {key: values[:n, -1] for key, values in self.info.items()}
        return self.reward_fn(self.achieved[:n, -1], self.goal[:n, -1], info) == 0

    def relabel(
        self,
        obs: np.ndarray,
        achieved: np.ndarray,
        goal: np.ndarray,
        action: np.ndarray,
        info: dict[str, np.ndarray],
        episodes: np.ndarray,
        rng: np.random.Generator,
        steps: np.ndarray | None = None,
    ) -> Batch:
        """One transition of each listed episode of the given episode arrays, at a uniform step
        (or at ``steps``), with HER relabelling. Only the sampled elements are read."""
        n = len(episodes)
        if steps is None:
            steps = rng.integers(0, self.horizon, n)
        goals = goal[episodes, steps]
        relabel = rng.random(n) < self.relabel_p
        if self.strategy == "future":
            later = steps + 1 + (rng.random(n) * (self.horizon - steps)).astype(int)
        else:
            later = np.full(n, self.horizon)
        goals[relabel] = achieved[episodes[relabel], later[relabel]]
        return Batch(
            obs=obs[episodes, steps],
            goal=goals,
            action=action[episodes, steps],
            reward=self.reward_fn(
                achieved[episodes, steps + 1],
                goals,
                {key: values[episodes, steps] for key, values in info.items()},
            ).astype(np.float32),
            next_obs=obs[episodes, steps + 1],
        )

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "obs": torch.from_numpy(self.obs[:n].copy()),
            "achieved": torch.from_numpy(self.achieved[:n].copy()),
            "goal": torch.from_numpy(self.goal[:n].copy()),
            "action": torch.from_numpy(self.action[:n].copy()),
            "info": {k: torch.from_numpy(v[:n].copy()) for k, v in self.info.items()},
            "marked": torch.from_numpy(self.marked[:n].copy()),
            "next_slot": self.next_slot,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = len(state["obs"])
        if n > self.capacity:
            raise ValueError(f"checkpointed buffer holds {n} episodes, capacity is {self.capacity}")
        self.obs[:n] = state["obs"].numpy()
        self.achieved[:n] = state["achieved"].numpy()
        self.goal[:n] = state["goal"].numpy()
        self.action[:n] = state["action"].numpy()
        for key, values in self.info.items():
            values[:n] = state["info"][key].numpy()
        self.marked[:n] = state["marked"].numpy()
        self._marked_steps = None
        self.size = n
        self.next_slot = int(state["next_slot"])

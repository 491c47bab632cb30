"""The trained-policy file (``policy.pt``) a training run leaves: self-describing, pickle-free.

It holds the agent's state (networks, optimiser, normalisers) with what rebuilding the agent needs
(input sizes and network and DDPG configs), the env id and the test-success history, so that a
skill, the dashboard or a report can load it without the run's config.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from workbench.config import validate
from workbench.errors import WorkbenchInputError, first_line
from workbench.files import atomic_path
from workbench.rl.config import DDPGConfig, NetworkConfig
from workbench.rl.ddpg import DDPGAgent

POLICY_FILE = "policy.pt"
BEST_POLICY_FILE = "best_policy.pt"
"""Beside it in a task run's output: the agent of the epoch with the highest test success."""


def save_policy(
    path: Path, env_id: str, dims: tuple[int, int, int], train: Any, checkpoint: dict[str, Any]
) -> None:
    """Write ``checkpoint``'s agent and history with the env id, ``dims`` (obs, goal, action)
    and the ``train`` config's network and DDPG sections."""
    payload = {
        "env": env_id,
        "dims": list(dims),
        "network": train.network.model_dump(mode="json"),
        "ddpg": train.ddpg.model_dump(mode="json"),
        **{key: checkpoint[key] for key in ("agent", "history", "epoch", "env_steps")},
    }
    with atomic_path(path) as temporary:
        torch.save(payload, temporary)


MAX_POLICY_BYTES = 256 << 20
"""What a policy file may unpack to: a paper-sized one is under 1 MB, a 3 x 1000 one ~50 MB."""
MAX_DIM = 10_000


def read_policy(path: Path) -> dict[str, Any]:
    """The contents of a policy file, loaded without pickle and checked for shape: its
    unpacked size before anything is loaded, then its env id, sizes and configs."""
    if not path.is_file():
        raise WorkbenchInputError(f"policy file '{path}' is not a file")
    try:
        with zipfile.ZipFile(path) as archive:
            unpacked = sum(member.file_size for member in archive.infolist())
    except (zipfile.BadZipFile, OSError, ValueError):
        raise WorkbenchInputError(
            f"policy file '{path}' is not one torch.save wrote (no zip archive)"
        ) from None
    if unpacked > MAX_POLICY_BYTES:
        raise WorkbenchInputError(
            f"policy file '{path}' unpacks to {unpacked:,} bytes; a policy file may hold "
            f"{MAX_POLICY_BYTES:,}"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise WorkbenchInputError(
            f"policy file '{path}' cannot be read ({type(error).__name__})"
        ) from None
    try:
        check_payload(payload)
    except (ValueError, WorkbenchInputError) as error:
        raise WorkbenchInputError(f"policy file '{path}' is no policy: {error}") from None
    return payload


def check_payload(payload: Any) -> None:
    """ValueError naming the first thing ``payload`` lacks to describe an agent."""
    if not isinstance(payload, dict):
        raise ValueError(f"it holds a {type(payload).__name__}, not a mapping")
    missing = {"env", "dims", "network", "ddpg", "agent"} - set(payload)
    if missing:
        raise ValueError(f"it lacks {', '.join(sorted(missing))}")
    if not isinstance(payload["env"], str):
        raise ValueError(f"its env is {payload['env']!r}, not an env id")
    dims = payload["dims"]
    if not (
        isinstance(dims, list)
        and len(dims) == 3
        and all(isinstance(d, int) and not isinstance(d, bool) and 0 < d <= MAX_DIM for d in dims)
    ):
        raise ValueError(
            f"its dims {dims!r} are not three sizes (obs, goal, action) in 1-{MAX_DIM}"
        )
    for key, model in (("network", NetworkConfig), ("ddpg", DDPGConfig)):
        if not isinstance(payload[key], dict):
            raise ValueError(f"its {key} is a {type(payload[key]).__name__}, not a mapping")
        validate(model, payload[key])
    if not isinstance(payload["agent"], dict):
        raise ValueError(f"its agent is a {type(payload['agent']).__name__}, not a mapping")


def agent_from_payload(
    payload: dict[str, Any], agent_class: type[DDPGAgent] = DDPGAgent, **options: Any
) -> DDPGAgent:
    """The agent a policy file's contents describe, as ``agent_class`` (built with
    ``options`` beside the file's sizes and configs)."""
    obs_dim, goal_dim, action_dim = payload["dims"]
    agent = agent_class(
        obs_dim,
        goal_dim,
        action_dim,
        NetworkConfig(**payload["network"]),
        DDPGConfig(**payload["ddpg"]),
        **options,
    )
    try:
        agent.load_policy_state(payload["agent"])
    except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as error:
        raise WorkbenchInputError(
            f"the policy's agent state does not fit its dims {payload['dims']} and network "
            f"({type(error).__name__}: {first_line(error, 200)})"
        ) from None
    return agent


@dataclass(frozen=True)
class Policy:
    """A trained policy over primitive actions, ready to act: ``predict`` takes what a
    goal env's ``reset`` and ``step`` return (``workbench.load_policy``)."""

    agent: DDPGAgent
    env_id: str
    epoch: int

    def predict(
        self,
        observation: Mapping[str, np.ndarray],
        state: None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """The action for one goal-env observation (``observation`` and ``desired_goal``), or
        for a batch of them stacked on a leading axis, and no recurrent state: SB3's
        ``predict``. The actor is deterministic (DDPG's exploration noise belongs to training,
        as in SB3's DDPG and TD3), so ``deterministic`` changes nothing; ``state`` and
        ``episode_start`` are SB3's recurrent arguments, unused."""
        obs = np.asarray(observation["observation"], np.float32)
        goal = np.asarray(observation["desired_goal"], np.float32)
        if obs.ndim == 1:
            return self.agent.act(obs[None], goal[None])[0], None
        return self.agent.act(obs, goal), None


def load_policy(path: str | Path) -> Policy:
    """The policy in ``path`` (a ``policy.pt`` a task run or a skill left), checked as
    ``workbench evaluate`` checks it::

        import gymnasium as gym, workbench
        policy = workbench.load_policy("workbench-home/stages/IDENTITY/policy.pt")
        env = gym.make(policy.env_id)
        observation, _ = env.reset(seed=0)
        action, _ = policy.predict(observation, deterministic=True)
        observation, reward, terminated, truncated, info = env.step(action)
    """
    from workbench.envs.registry import register_envs  # so that gym.make knows its env

    register_envs()
    agent, payload = load_agent(Path(path))
    return Policy(agent, payload["env"], int(payload.get("epoch", 0)))


def load_agent(path: Path) -> tuple[DDPGAgent, dict[str, Any]]:
    """The agent stored in a policy file, and the file's contents."""
    payload = read_policy(path)
    return agent_from_payload(payload), payload

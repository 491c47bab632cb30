"""The trained-policy file (``policy.pt``) a training run leaves: self-describing, pickle-free.

It holds the agent's state (networks, optimiser, normalisers) with what rebuilding the agent needs
(input sizes and network and DDPG configs), the env id and the test-success history, so that a
skill, the dashboard or a report can load it without the run's config.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from workbench.errors import WorkbenchInputError
from workbench.files import atomic_path
from workbench.rl.config import DDPGConfig, NetworkConfig
from workbench.rl.ddpg import DDPGAgent

POLICY_FILE = "policy.pt"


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


def read_policy(path: Path) -> dict[str, Any]:
    """The raw contents of a policy file, loaded without pickle."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise WorkbenchInputError(
            f"policy file '{path}' cannot be read ({type(error).__name__})"
        ) from None
    missing = {"env", "dims", "network", "ddpg", "agent"} - set(payload)
    if missing:
        raise WorkbenchInputError(f"policy file '{path}' lacks {', '.join(sorted(missing))}")
    return payload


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
    agent.load_policy_state(payload["agent"])
    return agent


def load_agent(path: Path) -> tuple[DDPGAgent, dict[str, Any]]:
    """The agent stored in a policy file, and the file's contents."""
    payload = read_policy(path)
    return agent_from_payload(payload), payload

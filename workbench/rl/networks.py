"""Actor and critic MLPs of DDPG over (observation, goal) inputs."""

from __future__ import annotations

import itertools

import torch
from torch import nn

from workbench.rl.config import NetworkConfig


def mlp(sizes: list[int], layer_norm: bool) -> nn.Sequential:
    """Hidden layers ``sizes[0] -> sizes[1] -> ...``, each Linear (+ LayerNorm) + ReLU."""
    layers: list[nn.Module] = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        layers.append(nn.Linear(fan_in, fan_out))
        if layer_norm:
            layers.append(nn.LayerNorm(fan_out))
        layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """pi(s, g) in [-1, 1]^action_dim."""

    def __init__(self, input_dim: int, action_dim: int, config: NetworkConfig) -> None:
        super().__init__()
        self.body = mlp([input_dim, *config.hidden], config.layer_norm)
        self.head = nn.Linear(config.hidden[-1], action_dim)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.head(self.body(inputs)))


class Critic(nn.Module):
    """Q(s, g, a). The action joins the state at the input, or after the first hidden layer as
    in the authors' code (``critic_action='first_hidden'``)."""

    def __init__(self, input_dim: int, action_dim: int, config: NetworkConfig) -> None:
        super().__init__()
        hidden = config.hidden
        self.action_late = config.critic_action == "first_hidden"
        if self.action_late:
            self.first = mlp([input_dim, hidden[0]], config.layer_norm)
            self.rest = mlp([hidden[0] + action_dim, *hidden[1:]], config.layer_norm)
        else:
            self.first = nn.Identity()
            self.rest = mlp([input_dim + action_dim, *hidden], config.layer_norm)
        self.head = nn.Linear(hidden[-1], 1)

    def forward(self, inputs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        features = torch.cat([self.first(inputs), actions], dim=-1)
        return self.head(self.rest(features)).squeeze(-1)

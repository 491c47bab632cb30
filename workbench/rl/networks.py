"""Actor and critic MLPs of DDPG over (observation, goal) inputs.

The forward passes call ``F.linear`` on the layers' parameters directly rather than going
through ``Module.__call__`` per layer: at 3 x 64 the per-call overhead of modules is a large part
of an update. The critic can also run with detached weights (``frozen=True``), which gives the
actor its policy gradient without computing critic weight gradients.
"""

from __future__ import annotations

import itertools
from typing import cast

import torch
from torch import nn
from torch.nn import functional as F

from workbench.rl.config import NetworkConfig


class MLPLayers(nn.Module):
    """Linear (+ LayerNorm) + ReLU layers ``sizes[0] -> sizes[1] -> ...``."""

    def __init__(self, sizes: list[int], layer_norm: bool) -> None:
        super().__init__()
        self.linears = nn.ModuleList(
            nn.Linear(fan_in, fan_out) for fan_in, fan_out in itertools.pairwise(sizes)
        )
        self.norms = nn.ModuleList(nn.LayerNorm(n) for n in sizes[1:]) if layer_norm else None

    def forward(self, x: torch.Tensor, frozen: bool = False) -> torch.Tensor:
        for index, module in enumerate(self.linears):
            linear = cast(nn.Linear, module)
            weight: torch.Tensor = linear.weight
            bias: torch.Tensor = linear.bias
            if frozen:
                weight, bias = weight.detach(), bias.detach()
            x = F.linear(x, weight, bias)
            if self.norms is not None:
                norm = cast(nn.LayerNorm, self.norms[index])
                w, b = (
                    (norm.weight.detach(), norm.bias.detach())
                    if frozen
                    else (norm.weight, norm.bias)
                )
                x = F.layer_norm(x, norm.normalized_shape, w, b, norm.eps)
            x = F.relu(x)
        return x


def _head(linear: nn.Linear, x: torch.Tensor, frozen: bool) -> torch.Tensor:
    if frozen:
        return F.linear(x, linear.weight.detach(), linear.bias.detach())
    return F.linear(x, linear.weight, linear.bias)


class Actor(nn.Module):
    """pi(s, g) in [-1, 1]^action_dim."""

    def __init__(self, input_dim: int, action_dim: int, config: NetworkConfig) -> None:
        super().__init__()
        self.body = MLPLayers([input_dim, *config.hidden], config.layer_norm)
        self.head = nn.Linear(config.hidden[-1], action_dim)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.pre_activation(inputs))

    def pre_activation(self, inputs: torch.Tensor) -> torch.Tensor:
        """The head's output before the tanh (PAS bounds it by inverting gradients instead)."""
        return _head(self.head, self.body(inputs), frozen=False)


class Critic(nn.Module):
    """Q(s, g, a). The action joins the state at the input, or after the first hidden layer as
    in the authors' code (``critic_action='first_hidden'``)."""

    def __init__(self, input_dim: int, action_dim: int, config: NetworkConfig) -> None:
        super().__init__()
        hidden = config.hidden
        self.action_late = config.critic_action == "first_hidden"
        self.first: MLPLayers | None
        if self.action_late:
            self.first = MLPLayers([input_dim, hidden[0]], config.layer_norm)
            self.rest = MLPLayers([hidden[0] + action_dim, *hidden[1:]], config.layer_norm)
        else:
            self.first = None
            self.rest = MLPLayers([input_dim + action_dim, *hidden], config.layer_norm)
        self.head = nn.Linear(hidden[-1], 1)

    def forward(
        self, inputs: torch.Tensor, actions: torch.Tensor, frozen: bool = False
    ) -> torch.Tensor:
        features = inputs if self.first is None else self.first(inputs, frozen)
        hidden = self.rest(torch.cat([features, actions], dim=-1), frozen)
        return _head(self.head, hidden, frozen).squeeze(-1)

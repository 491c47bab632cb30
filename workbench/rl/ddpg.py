"""DDPG over (observation, goal) inputs, as in the HER baselines the paper builds on."""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from workbench.errors import WorkbenchInputError
from workbench.rl.config import DDPGConfig, NetworkConfig
from workbench.rl.flat_parameters import flatten, zero_gradients
from workbench.rl.her_buffer import Batch
from workbench.rl.networks import Actor, Critic
from workbench.rl.normalizer import RunningNormalizer


class Transitions(Protocol):
    """What an update learns from: a HER ``Batch``, or PAS's batch of macro transitions."""

    obs: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray


ActorTerm = Callable[["DDPGAgent"], tuple[torch.Tensor, dict[str, float]]]
"""A further term of the actor's loss, computed on the agent being updated, and what to log of
it (``DDPGAgent.update``)."""


class DDPGAgent:
    """Actor, critic, their polyak-averaged targets, Adam optimisers and input normalisers."""

    compiles_update = True
    """Whether ``DDPGConfig.compile`` compiles this agent's update (a subclass whose update
    must stay eager says no)."""

    def __init__(
        self,
        obs_dim: int,
        goal_dim: int,
        action_dim: int,
        network: NetworkConfig,
        config: DDPGConfig,
    ) -> None:
        self.config = config
        self.obs_norm = RunningNormalizer(obs_dim, clip=config.obs_clip)
        self.goal_norm = RunningNormalizer(goal_dim, clip=config.obs_clip)
        input_dim = obs_dim + goal_dim
        self.actor = Actor(input_dim, action_dim, network)
        self.critic = Critic(input_dim, action_dim, network)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        # One optimiser, one parameter group each: both gradients come from the same
        # parameters and are applied together, as in the HER baselines (one fused step), each
        # group one flat parameter (``flatten``: the same step, cheaper)
        self.flat_parameters = [flatten([self.actor]), flatten([self.critic])]
        self.optim = torch.optim.Adam(
            [
                {"params": [self.flat_parameters[0]], "lr": config.actor_lr},
                {"params": [self.flat_parameters[1]], "lr": config.critic_lr},
            ],
            fused=True,
        )
        self.q_min = -1.0 / (1.0 - config.gamma) if config.clip_target else -np.inf
        self.q_max = 0.0 if config.clip_target else np.inf
        self._losses = self.losses
        self.compile_seconds = 0.0  # spent compiling the update, before the first one
        if config.compile and self.compiles_update:
            self._losses = torch.compile(self.losses)
            self.compile_seconds = self._compile_update(obs_dim, goal_dim, action_dim)

    def to(self, device: torch.device) -> DDPGAgent:
        """Networks and normalisers moved to ``device`` (in place): an agent to evaluate
        there, no longer to update (its layers leave the flat parameters the optimiser steps;
        ``act`` and ``q_value`` return numpy, so they need the CPU)."""
        for network in (self.actor, self.critic, self.actor_target, self.critic_target):
            network.to(device)
        self.obs_norm.to(device)
        self.goal_norm.to(device)
        return self

    def inputs(
        self, obs: np.ndarray | torch.Tensor, goal: np.ndarray | torch.Tensor
    ) -> torch.Tensor:
        obs = torch.as_tensor(obs, dtype=torch.float32)
        goal = torch.as_tensor(goal, dtype=torch.float32)
        return torch.cat([self.obs_norm(obs), self.goal_norm(goal)], dim=-1)

    @property
    def action_dim(self) -> int:
        return int(self.actor.head.out_features)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Deterministic actions for a batch of (obs, goal)."""
        return self.actor(self.inputs(obs, goal)).numpy()

    @torch.inference_mode()
    def q_value(self, obs: np.ndarray, goal: np.ndarray, action: np.ndarray) -> np.ndarray:
        inputs = self.inputs(obs, goal)
        return self.critic(inputs, torch.as_tensor(action, dtype=torch.float32)).numpy()

    def update(self, batch: Transitions, actor_term: ActorTerm | None = None) -> dict[str, float]:
        """One gradient step of critic and actor on a relabelled batch; with ``actor_term`` the
        actor's loss also holds that term (a method's, such as HERLASE's cloning of its
        skills' steps), and the update's log what the term reports.

        The actor's loss goes through the critic with detached weights, so one
        backward pass yields the critic's TD gradient and the actor's policy gradient and no
        more; one optimiser step applies both.
        """
        inputs = self.inputs(batch.obs, batch.goal)
        next_inputs = self.inputs(batch.next_obs, batch.goal)
        reward = torch.as_tensor(batch.reward)
        critic_loss, actor_loss, q_mean = self._losses(
            inputs, next_inputs, torch.as_tensor(batch.action), reward, self.discounts(batch)
        )
        extra: dict[str, float] = {}
        if actor_term is not None:
            term, extra = actor_term(self)
            actor_loss = actor_loss + term

        zero_gradients(self.flat_parameters)
        (critic_loss + actor_loss).backward()
        self.optim.step()
        if self.config.target_update == "per_update":
            self.update_targets()
        return {
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "q_mean": q_mean.item(),
            **extra,
        }

    def _compile_update(self, obs_dim: int, goal_dim: int, action_dim: int) -> float:
        """Compile the update's forward and backward graphs on a batch of zeros of the
        update's shapes (which changes no weight: the gradients are dropped); its seconds."""
        started = time.perf_counter()
        size = self.config.batch_size
        inputs, next_inputs = (torch.zeros(size, obs_dim + goal_dim) for _ in range(2))
        actions, reward = torch.zeros(size, action_dim), torch.zeros(size)
        # what the updates pass: a compiled constant, or a tensor with done_on_success
        zeros = np.zeros((size, 0), np.float32)
        discount = self.discounts(Batch(zeros, zeros, zeros, reward.numpy(), zeros))
        try:
            critic_loss, actor_loss, _ = self._losses(
                inputs, next_inputs, actions, reward, discount
            )
            (critic_loss + actor_loss).backward()
        except Exception as error:  # inductor's C++ build: no compiler, a broken toolchain
            raise WorkbenchInputError(
                f"train.ddpg.compile=true: torch.compile could not build the update "
                f"({type(error).__name__}: {str(error).splitlines()[0][:200]}); set "
                "train.ddpg.compile=false"
            ) from None
        zero_gradients(self.flat_parameters)
        return time.perf_counter() - started

    def losses(
        self,
        inputs: torch.Tensor,
        next_inputs: torch.Tensor,
        actions: torch.Tensor,
        reward: torch.Tensor,
        discount: float | torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The critic's TD loss, the actor's loss and the batch's mean Q, from normalised
        inputs: the tensor work of an update (what ``DDPGConfig.compile`` compiles)."""
        with torch.no_grad():
            next_actions = self.target_actions(next_inputs)
            next_q = self.critic_target(next_inputs, next_actions)
            target = torch.clamp(reward + discount * next_q, self.q_min, self.q_max)
        q = self.critic(inputs, actions)
        critic_loss = nn.functional.mse_loss(q, target)
        policy_actions, penalised = self.penalised_policy_actions(inputs)
        policy_q = self.critic(inputs, policy_actions, frozen=True)
        actor_loss = -policy_q.mean() + self.action_penalty(penalised)
        return critic_loss, actor_loss, q.detach().mean()

    def target_actions(self, next_inputs: torch.Tensor) -> torch.Tensor:
        """The target actor's actions, as the TD target's critic sees them."""
        return self.actor_target(next_inputs)

    def policy_actions(self, inputs: torch.Tensor) -> torch.Tensor:
        """The actor's actions, as the actor's loss shows them to the critic."""
        return self.actor(inputs)

    def penalised_policy_actions(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's actions and what the action penalty reads of them: the same actions,
        or their pre-activation (``action_penalty_on``)."""
        if self.config.action_penalty_on == "action":
            actions = self.policy_actions(inputs)
            return actions, actions
        pre_activation = self.actor.pre_activation(inputs)
        return torch.tanh(pre_activation), pre_activation

    def discounts(self, batch: Transitions) -> float | torch.Tensor:
        """The TD target's discount of each transition: gamma for one-step transitions, and
        with ``done_on_success`` none for those that reach their goal (reward 0)."""
        if self.config.done_on_success:
            return torch.as_tensor(self.config.gamma * (batch.reward < 0), dtype=torch.float32)
        return self.config.gamma

    def action_penalty(self, actions: torch.Tensor) -> torch.Tensor | float:
        """The actor loss's L2 penalty on its (pre-noise) actions, or their pre-activation."""
        return self.config.action_l2 * actions.square().mean()

    def _online_names(self) -> tuple[str, ...]:
        """The trained networks, each with a polyak-averaged copy named ``NAME_target``."""
        return ("actor", "critic")

    def end_cycle(self) -> None:
        """A cycle's updates are done: the targets' polyak step, unless they take one after
        every update (``target_update="per_update"``)."""
        if self.config.target_update == "per_cycle":
            self.update_targets()

    @torch.no_grad()
    def update_targets(self) -> None:
        keep = self.config.polyak
        for name in self._online_names():
            online, target = getattr(self, name), getattr(self, f"{name}_target")
            target_params = list(target.parameters())
            torch._foreach_mul_(target_params, keep)
            torch._foreach_add_(target_params, list(online.parameters()), alpha=1.0 - keep)

    def _network_names(self) -> tuple[str, ...]:
        online = self._online_names()
        return (*online, *(f"{name}_target" for name in online))

    def state_dict(self) -> dict[str, Any]:
        return {
            **{name: getattr(self, name).state_dict() for name in self._network_names()},
            "optim": self.optim.state_dict(),
            "obs_norm": self.obs_norm.state_dict(),
            "goal_norm": self.goal_norm.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """The whole state of a checkpoint, to train on from it."""
        self.load_policy_state(state)
        self.optim.load_state_dict(state["optim"])

    def load_policy_state(self, state: dict[str, Any]) -> None:
        """The networks and normalisers of ``state``, all that acting and evaluating use;
        the optimiser's state, which a policy file also holds, is left alone."""
        for name in self._network_names():
            getattr(self, name).load_state_dict(state[name])
        self.obs_norm.load_state_dict(state["obs_norm"])
        self.goal_norm.load_state_dict(state["goal_norm"])

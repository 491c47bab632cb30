"""HER + parameter-space noise (Plappert et al., 2018): explore with a perturbed copy of the actor.

At the start of every episode the copy is reset to the current actor's weights plus Gaussian
noise of scale sigma on every weight and bias of its linear layers (LayerNorm gains and biases
are left alone, so the normalised layers keep the perturbation's effect even across layers).
Before resampling, sigma is adapted on the observations of the episode just played: the
distance ``sqrt(mean((pi(s) - pi~(s))^2))`` between unperturbed and perturbed actions is
compared with the target ``delta``; sigma shrinks by ``adaptation`` when the distance is above
it and grows otherwise.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from workbench.methods.her_paramnoise.config import ParamNoiseConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.explorer import RANDOM_RATE, Explorer, Policy

if TYPE_CHECKING:
    from workbench.methods.spec import MethodRun
    from workbench.rl.vec_env import LockstepGoalEnvs


class ParamNoiseExplorer(Explorer):
    def __init__(
        self,
        agent: DDPGAgent,
        config: ParamNoiseConfig,
        action_dim: int,
        rng: np.random.Generator,
        generator: torch.Generator,
    ) -> None:
        self.agent, self.config, self.action_dim = agent, config, action_dim
        self.rng, self.generator = rng, generator
        self.std = config.initial_std
        self.perturbed = copy.deepcopy(agent.actor).requires_grad_(False)
        self.seen: list[torch.Tensor] = []
        self.distance = float("nan")
        self.random_actions = self.actions = self.last_batch = 0

    def start_episodes(self, env_indices: np.ndarray) -> None:
        if self.seen:
            self.adapt(torch.cat(self.seen))
        self.seen = []
        self.perturb()

    @torch.no_grad()
    def perturb(self) -> None:
        self.perturbed.load_state_dict(self.agent.actor.state_dict())
        for module in self.perturbed.modules():
            if isinstance(module, torch.nn.Linear):
                for parameter in (module.weight, module.bias):
                    noise = torch.randn(parameter.shape, generator=self.generator)
                    parameter.add_(self.std * noise)

    @torch.no_grad()
    def adapt(self, inputs: torch.Tensor) -> None:
        difference = self.agent.actor(inputs) - self.perturbed(inputs)
        self.distance = float(difference.square().mean().sqrt())
        if self.distance > self.config.target_delta:
            self.std /= self.config.adaptation
        else:
            self.std *= self.config.adaptation

    @torch.no_grad()
    def act(
        self, observations: dict[str, np.ndarray], policy: Policy, progress: float
    ) -> np.ndarray:
        inputs = self.agent.inputs(observations["observation"], observations["desired_goal"])
        self.seen.append(inputs)
        actions = self.perturbed(inputs).numpy().copy()
        uniform = self.rng.random(len(actions)) < self.config.random_eps
        actions[uniform] = self.rng.uniform(-1.0, 1.0, (int(uniform.sum()), self.action_dim))
        self.random_actions += int(uniform.sum())
        self.actions += len(actions)
        self.last_batch = len(actions)
        return actions.astype(np.float32)

    def metrics(self) -> dict[str, float]:
        rate = self.random_actions / max(self.actions, 1)
        self.random_actions = self.actions = 0
        return {
            RANDOM_RATE: rate,
            "explore/param_noise_std": self.std,
            "explore/param_noise_distance": self.distance,
        }

    def state_dict(self) -> dict[str, Any]:
        """sigma, the generator, and the last episode's perturbed actor and inputs (the next
        episode's start adapts sigma on them)."""
        seen = torch.cat(self.seen) if self.seen else torch.zeros(0)
        perturbed = {k: v.clone() for k, v in self.perturbed.state_dict().items()}
        return {
            "std": self.std,
            "generator": self.generator.get_state(),
            "seen": seen,
            "perturbed": perturbed,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.std = float(state["std"])
        self.generator.set_state(state["generator"])
        self.seen = [state["seen"]] if len(state["seen"]) else []
        self.perturbed.load_state_dict(state["perturbed"])


def explorer_for_run(
    run: MethodRun, envs: LockstepGoalEnvs, agent: DDPGAgent, rng: np.random.Generator
) -> ParamNoiseExplorer:
    """HER + ParamNoise's explorer of a task run (``METHODS["her_paramnoise"]``)."""
    generator = torch.Generator().manual_seed(run.spec.seed)
    return ParamNoiseExplorer(agent, run.section(ParamNoiseConfig), envs.action_dim, rng, generator)

"""HERLASE's cloning term (``lookahead.imitation``, beyond the paper): the task policy's actor
also learns the actions the skills executed, Q-filtered as Nair et al. (2018) do with
demonstrations. It plugs into the step trainer's updates as an extra term of the actor's loss;
the steps it clones are those the explorer marked in the replay buffer (a skill acted)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from workbench.methods.herlase.config import ImitationConfig, LookaheadConfig
from workbench.rl.ddpg import ActorTerm, DDPGAgent
from workbench.rl.her_buffer import Batch, HerReplayBuffer

if TYPE_CHECKING:
    from workbench.methods.spec import MethodRun


class SkillStepCloning:
    """Draws the skill-executed transitions of each update and their cloning term."""

    def __init__(self, config: ImitationConfig, buffer: HerReplayBuffer) -> None:
        self.config, self.buffer = config, buffer

    def draw(self, rng: np.random.Generator) -> ActorTerm | None:
        """This update's term: a batch of marked steps, relabelled as HER's (None while the
        buffer holds none)."""
        demos = self.buffer.sample_marked(self.config.batch_size, rng)
        if demos is None:
            return None

        def term(agent: DDPGAgent) -> tuple[torch.Tensor, dict[str, float]]:
            loss, kept = cloning_loss(agent, demos, self.config.q_filter)
            return self.config.weight * loss, {"bc_loss": loss.item(), "bc_kept_fraction": kept}

        return term


def cloning_loss(agent: DDPGAgent, demos: Batch, q_filter: bool) -> tuple[torch.Tensor, float]:
    """Squared error of the actor's action against each demonstrated one, kept where the
    critic rates the demonstrated action higher (all of them without the filter); and the
    fraction kept."""
    inputs = agent.inputs(demos.obs, demos.goal)
    demo_actions = torch.as_tensor(demos.action)
    actions = agent.actor(inputs)
    if q_filter:
        with torch.no_grad():
            keep = (agent.critic(inputs, demo_actions) > agent.critic(inputs, actions)).float()
    else:
        keep = torch.ones(len(demo_actions))
    error = (actions - demo_actions).square().sum(-1)
    return (keep * error).mean(), keep.mean().item()


def cloning_for_run(run: MethodRun, buffer: HerReplayBuffer) -> SkillStepCloning | None:
    """The run's cloning term, if its ``lookahead.imitation`` asks for one."""
    imitation = run.section(LookaheadConfig).imitation
    return None if imitation is None else SkillStepCloning(imitation, buffer)

"""The networks the look-ahead search asks (u, T and the skill critics) on the search's device.

On the CPU they are the skill library's own. On a CUDA device they are copies made there once;
the search hands them CPU tensors and gets CPU tensors back, one transfer each way per batched
call, so the tree's bookkeeping and its random draws stay on the CPU and are the same on either
device. A skill's models refitted during training (``lookahead.refit``) are copied again by
``refresh``.
"""

from __future__ import annotations

import copy

import torch

from workbench.models.skill_model import SkillModel
from workbench.skills.skill import Skill


class SearchNetworks:
    def __init__(self, skills: list[Skill], models: list[SkillModel], device: str) -> None:
        self.device = torch.device(device)
        self.models = models
        self.elsewhere = self.device.type != "cpu"
        self._skills = [skill.on(self.device) for skill in skills] if self.elsewhere else skills
        self._models = [self._placed(model) for model in models]

    def _placed(self, model: SkillModel) -> SkillModel:
        return copy.deepcopy(model).to(self.device) if self.elsewhere else model

    def refresh(self, index: int) -> None:
        """Skill ``index``'s models changed (refitted or restored): copy them again."""
        self._models[index] = self._placed(self.models[index])

    def success_probability(
        self, index: int, states: torch.Tensor, subgoals: torch.Tensor
    ) -> torch.Tensor:
        """u of skill ``index`` (``SkillModel.success_probability``)."""
        return self._models[index].success_probability(*self._there(states, subgoals)).cpu()

    def final_states(
        self, index: int, states: torch.Tensor, subgoals: torch.Tensor
    ) -> torch.Tensor:
        """T of skill ``index`` (``SkillModel.final_states``)."""
        return self._models[index].final_states(*self._there(states, subgoals)).cpu()

    def q_value(self, index: int, states: torch.Tensor, subgoals: torch.Tensor) -> torch.Tensor:
        """The critic's Q(s, g, pi(s, g)) of skill ``index`` (``Skill.q_value``)."""
        return self._skills[index].q_value(*self._there(states, subgoals)).cpu()

    def _there(self, *tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(tensor.to(self.device) for tensor in tensors)

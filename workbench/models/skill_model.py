"""A skill's coarse dynamics: successor model T(s, g) -> s_final and success model u(s, g).

Both read the task state ``s`` (the 25-D observation) and the skill's sub-goal ``g``, normalised
by the training data's mean and std. T predicts the change of state over the whole skill run
(``s_final - s``, normalised; predicting the change rather than the state makes "nothing moves"
the zero output, which most records are close to for most coordinates), u the logit of
reaching the sub-goal.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, Literal

import torch
from pydantic import Field
from torch import nn

from workbench.config import MAX_BATCH, MAX_COUNT, MAX_RATE, MAX_WIDTH, StrictModel
from workbench.errors import WorkbenchInputError
from workbench.files import atomic_path

Width = Annotated[int, Field(ge=1, le=MAX_WIDTH)]

MODEL_FILE = "skill_model.pt"


class SkillModelConfig(StrictModel):
    """Architecture and fitting of T and u (defaults: the paper; see docs/fidelity.md)."""

    successor_data: Literal["all", "successes"] = Field(
        "all",
        description="records T is fitted on: all (the paper), or only those that reached their "
        "sub-goal, the outcomes a search keeps (u > 0.5), so that T predicts them rather "
        "than the mean of successes and failures",
    )

    successor_hidden: list[Width] = Field([1000, 1000, 1000], min_length=1, max_length=16)
    success_hidden: list[Width] = Field([50, 100], min_length=1, max_length=16)
    layer_norm: bool = Field(False, description="LayerNorm after hidden layers (authors' code)")
    successor_lr: float = Field(
        1e-4, gt=0, le=MAX_RATE, description="Adam lr of T (paper prints 1e-5, its code uses 1e-4)"
    )
    success_lr: float = Field(1e-3, gt=0, le=MAX_RATE, description="Adam lr of u")
    batch_size: int = Field(
        64, ge=1, le=MAX_BATCH, description="records per gradient step (authors' code)"
    )
    max_epochs: int = Field(
        200, ge=1, le=MAX_COUNT, description="upper bound on passes over the training split"
    )
    patience: int = Field(
        10, ge=1, le=MAX_COUNT, description="epochs without validation improvement before stop"
    )
    validation_fraction: float = Field(0.1, gt=0, lt=0.5, description="early-stopping split")
    test_fraction: float = Field(0.1, gt=0, lt=0.5, description="held-out split for the report")


def mlp(sizes: list[int], layer_norm: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    pairs = list(itertools.pairwise(sizes))
    for index, (fan_in, fan_out) in enumerate(pairs):
        layers.append(nn.Linear(fan_in, fan_out))
        if index < len(pairs) - 1:
            if layer_norm:
                layers.append(nn.LayerNorm(fan_out))
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class SkillModel(nn.Module):
    """T and u of one skill, with their input and output normalisation as buffers."""

    input_mean: torch.Tensor
    input_std: torch.Tensor
    delta_mean: torch.Tensor
    delta_std: torch.Tensor

    def __init__(self, state_dim: int, goal_dim: int, config: SkillModelConfig) -> None:
        super().__init__()
        self.state_dim, self.goal_dim = state_dim, goal_dim
        self.config = config
        inputs = state_dim + goal_dim
        self.successor = mlp([inputs, *config.successor_hidden, state_dim], config.layer_norm)
        self.success = mlp([inputs, *config.success_hidden, 1], config.layer_norm)
        self.register_buffer("input_mean", torch.zeros(inputs))
        self.register_buffer("input_std", torch.ones(inputs))
        self.register_buffer("delta_mean", torch.zeros(state_dim))
        self.register_buffer("delta_std", torch.ones(state_dim))

    def set_normalisation(self, states: torch.Tensor, goals: torch.Tensor, finals: torch.Tensor):
        inputs = torch.cat([states, goals], dim=-1)
        delta = finals - states
        self.input_mean.copy_(inputs.mean(0))
        self.input_std.copy_(inputs.std(0).clamp_min(1e-3))
        self.delta_mean.copy_(delta.mean(0))
        self.delta_std.copy_(delta.std(0).clamp_min(1e-4))

    def normalised_inputs(self, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        return (torch.cat([states, goals], dim=-1) - self.input_mean) / self.input_std

    def normalised_delta(self, states: torch.Tensor, finals: torch.Tensor) -> torch.Tensor:
        return (finals - states - self.delta_mean) / self.delta_std

    def success_logit(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.success(inputs).squeeze(-1)

    @torch.inference_mode()
    def predict(
        self, states: torch.Tensor, subgoals: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted final states ``[n, state_dim]`` and success probabilities ``[n]``."""
        return self.final_states(states, subgoals), self.success_probability(states, subgoals)

    @torch.inference_mode()
    def success_probability(self, states: torch.Tensor, subgoals: torch.Tensor) -> torch.Tensor:
        """u alone, ``[n]``: the search asks T only about the children u keeps."""
        inputs = self.normalised_inputs(states.float(), subgoals.float())
        return torch.sigmoid(self.success_logit(inputs))

    @torch.inference_mode()
    def final_states(self, states: torch.Tensor, subgoals: torch.Tensor) -> torch.Tensor:
        """T alone: the predicted final states ``[n, state_dim]``."""
        inputs = self.normalised_inputs(states.float(), subgoals.float())
        return states + self.successor(inputs) * self.delta_std + self.delta_mean


def save_skill_model(path: Path, skill: str, model: SkillModel) -> None:
    payload = {
        "skill": skill,
        "state_dim": model.state_dim,
        "goal_dim": model.goal_dim,
        "config": model.config.model_dump(mode="json"),
        "weights": model.state_dict(),
    }
    with atomic_path(path) as temporary:
        torch.save(payload, temporary)


HALF_PRECISION_MIN_ELEMENTS = 4096


def write_half_precision(source: Path, target: Path) -> None:
    """A copy of the saved skill model ``source`` with T's weight matrices stored as float16
    (its 1000 x 1000 layers are nearly all of a library's bytes); loading casts them back to
    float32. u (which decides the pruning), the normalisation buffers and small tensors keep
    float32."""
    payload = torch.load(source, map_location="cpu", weights_only=True)
    payload["weights"] = {
        key: value.half()
        if key.startswith("successor.") and value.numel() >= HALF_PRECISION_MIN_ELEMENTS
        else value
        for key, value in payload["weights"].items()
    }
    with atomic_path(target) as temporary:
        torch.save(payload, temporary)


def load_skill_model(path: Path) -> tuple[str, SkillModel]:
    """The skill's name and its fitted model, loaded without pickle."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        model = SkillModel(
            payload["state_dim"], payload["goal_dim"], SkillModelConfig(**payload["config"])
        )
        model.load_state_dict(payload["weights"])
    except Exception as error:
        raise WorkbenchInputError(
            f"skill model '{path}' cannot be read ({type(error).__name__}: {error})"
        ) from None
    return payload["skill"], model.eval()

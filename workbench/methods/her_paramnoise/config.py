"""HER + ParamNoise's section of a task run: adaptive parameter-space noise (Plappert et al.)."""

from __future__ import annotations

from pydantic import Field

from workbench.config import MAX_WEIGHT, StrictModel


class ParamNoiseConfig(StrictModel):
    initial_std: float = Field(
        0.02,
        gt=0,
        le=MAX_WEIGHT,
        description="initial sigma of the weight noise (0.1 already moves the LayerNorm actor's "
        "actions by ~0.4 on FetchReach)",
    )
    target_delta: float = Field(
        0.2,
        gt=0,
        le=MAX_WEIGHT,
        description="target distance between perturbed and unperturbed actions",
    )
    adaptation: float = Field(
        1.01, gt=1, le=100, description="sigma's multiplicative adaptation step"
    )
    random_eps: float = Field(
        0.3,
        ge=0,
        le=1,
        description="probability of a uniform random action on top, as HER's (without it the "
        "perturbed actor alone did not learn FetchReach in 4 epochs)",
    )

"""PAS's and HER-PAS's section of a task run: the meta-controller."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from workbench.config import MAX_WEIGHT, StrictModel


class MacroConfig(StrictModel):
    """How the meta-controller chooses its skill and what its critic is shown."""

    choice: Literal["gumbel_softmax", "scores"] = Field(
        "gumbel_softmax",
        description="'scores': one bounded score per skill, the best one runs (Hausknecht and "
        "Stone); 'gumbel_softmax': logits per skill, the skill sampled from their softmax by "
        "the Gumbel trick, the critic shown its one-hot, gradients straight through (authors' "
        "code)",
    )
    temperature: float = Field(
        1.0,
        gt=0,
        le=MAX_WEIGHT,
        description="Gumbel-softmax temperature of the actor's straight-through gradient (the "
        "sampled skill does not depend on it)",
    )
    commit: int | None = Field(
        None,
        ge=1,
        le=10_000,
        description="steps a chosen skill runs for: None runs it until it terminates (sub-goal "
        "reached, its step limit, the task's goal reached); N runs it N steps, whatever "
        "happens (authors' code: 10); either way no longer than the episode",
    )
    hindsight: Literal["final", "future"] = Field(
        "final",
        description="HER-PAS's relabelling: 'final' stores every macro transition of a failed "
        "episode again with g' = s_T (paper); 'future' stores every macro transition again "
        "with the goal achieved at the end of itself or of a later one of its episode",
    )
    critic_params: Literal["chosen", "all"] = Field(
        "chosen",
        description="parameters the critic is shown: the chosen skill's, the others' zeroed, "
        "or every skill's",
    )

"""HERLASE's section of a task run: what a profile's ``lookahead`` section holds."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from workbench.config import MAX_BATCH, MAX_COUNT, MAX_RATE, MAX_UPDATES, MAX_WEIGHT, StrictModel
from workbench.search.config import SearchConfig


class ImitationConfig(StrictModel):
    """A behaviour-cloning term on the actor for the steps the look-ahead's skills executed,
    Q-filtered as Nair et al. (2018) do with demonstrations: the actor is pulled towards a
    skill's action only where the critic rates that action above the actor's own. The cloned
    steps' goals are relabelled as HER relabels the replay batch's. (Variants that cloned
    towards other goals, or only the steps that moved the object, or the solved episodes,
    reached no table start; docs/notebook.md, "Cloning the skills' steps, four ways".)"""

    weight: float = Field(
        1.0,
        gt=0,
        le=MAX_WEIGHT,
        description="weight of the squared action error in the actor's loss",
    )
    batch_size: int = Field(
        128, ge=1, le=MAX_BATCH, description="skill-executed transitions per update"
    )
    q_filter: bool = Field(
        True, description="clone a skill's action only where Q(s, a_skill) > Q(s, pi(s))"
    )


class RefitConfig(StrictModel):
    """Refitting each skill's T and u online on its calls executed in the task (beyond the
    paper, whose named limitation is that the models never change: a scene its skill data never
    saw, like the high wall, stays mispredicted)."""

    every_calls: int = Field(
        50,
        ge=1,
        le=MAX_COUNT,
        description="refit a skill's models after this many more of its finished calls",
    )
    steps: int = Field(100, ge=1, le=MAX_UPDATES, description="Adam steps per refit")
    batch_size: int = Field(64, ge=1, le=MAX_BATCH, description="executed calls per step")
    lr: float = Field(
        1e-4, gt=0, le=MAX_RATE, description="Adam learning rate (T's when it was fitted)"
    )
    capacity: int = Field(
        5000, ge=1, le=MAX_COUNT, description="most recent executed calls kept per skill"
    )


class LookaheadConfig(StrictModel):
    """HERLASE: when to plan, and the search it plans with."""

    eps_start: float = Field(1.0, ge=0, le=1, description="planning probability at the start")
    eps_end: float = Field(0.001, ge=0, le=1, description="planning probability at the end")
    search: SearchConfig = SearchConfig()
    refit: RefitConfig | None = Field(
        None, description="refit T and u online on the executed skill calls (off: the paper)"
    )
    imitation: ImitationConfig | None = Field(
        None,
        description="clone the skills' executed actions into the task policy, Q-filtered "
        "(beyond the paper; off by default)",
    )
    commit: int | None = Field(
        None,
        ge=1,
        le=10_000,
        description="end a skill's call once its skill has acted this many steps, ignoring its "
        "sub-goal, step limit and the task's goal (authors' code: 10, commit_for); default: "
        "the paper's termination",
    )
    call_steps: Literal["skill_acted", "since_start"] = Field(
        "skill_acted",
        description="what a call's step count (for `commit` and the skill's step limit) "
        "counts under the per-step hand-over: 'skill_acted', the steps its skill acted (the "
        "authors' training loop, num_skill_steps); 'since_start', every env step since the "
        "call began, whoever acted (the skill's episode length read as time), so that late in "
        "training a call ends as soon as in the first epoch and a new search replans from where "
        "the object now is. Under 'per_call' both count the same steps",
    )
    handover: Literal["per_step", "per_call"] = Field(
        "per_step",
        description="when the skills act: 'per_step', the paper's Algorithm 1 and the authors' "
        "training loop: eps is drawn at every step, the running skill acts on the steps the "
        "draw wins and the policy (with noise) on the others, a new search starts only on a "
        "winning step with no skill running, and a call's termination is checked after every "
        "step, whoever acted (its step count: the steps its skill acted); 'per_call': eps is "
        "drawn only while no skill runs, and a skill "
        "once chosen acts on every step until its call ends",
    )

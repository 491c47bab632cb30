"""HERLASE (the paper's method): DDPG + HER explored by look-ahead search over the skills'
learned models, the env handed to the skill the search chose (Algorithm 1)."""

from __future__ import annotations

from workbench.methods.herlase.cloning import cloning_for_run
from workbench.methods.herlase.config import LookaheadConfig
from workbench.methods.herlase.explorer import explorer_for_run
from workbench.methods.spec import Section, step_method

SPECS = {
    "herlase": step_method(
        "HERLASE",
        explorer_for_run,
        uses_skills=True,
        sections={"lookahead": Section(LookaheadConfig, "HERLASE's planning")},
        actor_terms=cloning_for_run,
    )
}

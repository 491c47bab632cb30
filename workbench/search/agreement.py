"""Whether two skill libraries make the look-ahead search choose the same: the check behind a
library stored at lower precision (``workbench skills export --precision float16``).

Both libraries plan from the same states with the same random sub-goals (one generator seed
per plan); a plan agrees when its first (skill, sub-goal) is the same, or both find none.
"""

from __future__ import annotations

import numpy as np
import torch

from workbench.envs.registry import make_env
from workbench.envs.robot import ObservationLayout
from workbench.search.config import SearchConfig
from workbench.search.lookahead import LookaheadSearch
from workbench.skills.loaded import SkillLibrary

OBJECT = ObservationLayout.OBJECT_POS
AGREEMENT_TASKS = ("workbench/PickAndMove-v0", "workbench/PutAInsideB-v0")


def planning_states(plans: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(observation, goal) pairs: training-variant starts of the agreement tasks (the object
    in hand or on the table), each followed by 0-20 uniform random actions."""
    rng = np.random.default_rng(seed)
    states = []
    envs = {task: make_env(task) for task in AGREEMENT_TASKS}
    for index in range(plans):
        env = envs[AGREEMENT_TASKS[index % len(AGREEMENT_TASKS)]]
        obs, _ = env.reset(seed=seed * 100_000 + index)
        for _ in range(int(rng.integers(0, 21))):
            obs, *_ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        states.append((obs["observation"], obs["desired_goal"]))
    for env in envs.values():
        env.close()
    return states


def search_agreement(
    reference: SkillLibrary,
    candidate: SkillLibrary,
    plans: int = 200,
    config: SearchConfig | None = None,
    seed: int = 0,
) -> dict[str, float]:
    """Fraction of plans whose first step agrees, fraction of trees identical in shape and
    path, and the largest differences of u and of the predicted object position (cm) over
    the nodes of the identical trees."""
    config = config or SearchConfig()
    first, identical, du, dpos = 0, 0, 0.0, 0.0
    for index, (obs, goal) in enumerate(planning_states(plans, seed)):
        trees = []
        for library in (reference, candidate):
            skills, models = library.select("K1")
            generator = torch.Generator().manual_seed(seed * 100_000 + index)
            trees.append(LookaheadSearch(skills, models, config, generator).plan(obs, goal))
        a, b = trees
        steps = a.first_step, b.first_step
        if steps[0] is None or steps[1] is None:
            first += steps[0] is None and steps[1] is None
        else:
            first += steps[0][0] == steps[1][0] and np.array_equal(steps[0][1], steps[1][1])
        same_shape = len(a) == len(b) and np.array_equal(a.pruned, b.pruned)
        if same_shape and np.array_equal(a.path, b.path):
            identical += 1
            du = max(du, float(np.abs(a.success_prob - b.success_prob).max()))
            moved = np.abs(a.state[:, OBJECT] - b.state[:, OBJECT])  # NaN where pruned
            if np.isfinite(moved).any():
                dpos = max(dpos, float(np.nanmax(moved)) * 100)
    return {
        "plans": float(plans),
        "first_step_agreement": first / plans,
        "identical_trees": identical / plans,
        "max_success_prob_difference": du,
        "max_object_position_difference_cm": dpos,
    }

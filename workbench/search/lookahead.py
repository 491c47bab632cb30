"""Batched look-ahead tree search over skills and their coarse dynamics (paper Algorithm 2).

The tree grows a whole level at a time: every open node gets ``branching_factor`` children,
(skill, sub-goal) pairs sampled with replacement; per skill, one batched call of its success
model scores all of that level's children of that skill, then one call of its successor model
and critic scores those u keeps. Children with u <= ``success_threshold`` are pruned (recorded
with their u, without a predicted state, Q or value: NaN); the others are expanded at the
next level, up to ``max_height`` levels. A leaf (an unpruned node with no unpruned child) has
utility ``value_weight * (sum of the edge values Q^k(s, g_k, pi^k(s, g_k)) on its path) +
final_weight * r_final``, r_final being minus the distance between the leaf's predicted
achieved goal and the task's goal. The search returns the whole tree and the path to the best
leaf.

Where the authors' code departs from the paper, both are options: ``value_weight`` 0 (the
code) or 1 (the paper), ``choose="last_leaf"`` (the code's bug: the last leaf, not the best),
``availability="grasp_state"`` (only transfer once the object is held, else transit or grasp).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from workbench.envs.phases import held
from workbench.envs.robot import ObservationLayout
from workbench.models.skill_model import SkillModel
from workbench.search.config import SearchConfig
from workbench.search.networks import SearchNetworks
from workbench.search.tree import SearchTree
from workbench.skills.skill import Skill


class LookaheadSearch:
    """Plans over ``skills`` (with their fitted ``models``, in the same order)."""

    def __init__(
        self,
        skills: list[Skill],
        models: list[SkillModel],
        config: SearchConfig,
        generator: torch.Generator,
        reached: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        """``reached`` (achieved goals, goals -> bool per row) is the task's success test, which
        ``goal_leaves`` asks of each child's predicted object position."""
        if len(skills) != len(models) or not skills:
            raise ValueError("the search needs one fitted model per skill, and some skills")
        self.skills, self.models, self.config = skills, models, config
        self.generator = generator
        if config.goal_leaves and reached is None:
            raise ValueError("goal_leaves needs the task's success test (reached)")
        self.reached = reached
        self.names = tuple(skill.name for skill in skills)
        self.networks = SearchNetworks(skills, models, config.device)

    def refresh_model(self, index: int) -> None:
        """Skill ``index``'s models were changed in place (refitted, restored)."""
        self.networks.refresh(index)

    @torch.inference_mode()
    def plan(self, state: np.ndarray, goal: np.ndarray) -> SearchTree:
        """The search tree from the real ``state`` (a task observation) for the task ``goal``."""
        cfg = self.config
        root = torch.as_tensor(state, dtype=torch.float32)[None]
        goal_t = torch.as_tensor(goal, dtype=torch.float32)
        nodes = {
            "skill": [torch.full((1,), -1)],
            "subgoal": [torch.full((1, 3), float("nan"))],
            "state": [root],
            "success_prob": [torch.ones(1)],
            "q": [torch.zeros(1)],
            "value": [torch.zeros(1)],
            "parent": [torch.full((1,), -1)],
            "depth": [torch.zeros(1, dtype=torch.long)],
            "pruned": [torch.zeros(1, dtype=torch.bool)],
        }
        open_ids, open_states, open_values, size = (
            torch.zeros(1, dtype=torch.long),
            root,
            torch.zeros(1),
            1,
        )
        for depth in range(1, cfg.max_height + 1):
            if not len(open_ids):
                break
            parents = open_ids.repeat_interleave(cfg.branching_factor)
            parent_states = open_states.repeat_interleave(cfg.branching_factor, dim=0)
            skills = self._sample_skills(
                parent_states
                if cfg.availability_state == "parent"
                else root.expand_as(parent_states)
            )
            n = len(parents)
            subgoals = torch.zeros(n, 3)
            finals = torch.full_like(parent_states, float("nan"))  # a pruned child's stays NaN
            probs, q = torch.zeros(n), torch.full((n,), float("nan"))
            task_goals = goal_t.expand(n, 3)
            for index, skill in enumerate(self.skills):
                rows = torch.nonzero(skills == index).squeeze(1)
                if not len(rows):
                    continue
                s = parent_states[rows]
                g = skill.spec.sample_goals(s, task_goals[rows], cfg.goal_sampling, self.generator)
                subgoals[rows], probs[rows] = g, self.networks.success_probability(index, s, g)
                keep = probs[rows] > cfg.success_threshold
                if keep.any():  # T and the critic only for the children u keeps
                    kept = rows[keep]
                    finals[kept] = self.networks.final_states(index, s[keep], g[keep])
                    q[kept] = self.networks.q_value(index, s[keep], g[keep])
            pruned = probs <= cfg.success_threshold
            values = open_values.repeat_interleave(cfg.branching_factor) + cfg.value_weight * q
            ids = torch.arange(size, size + n)
            size += n
            for key, value in (
                ("skill", skills),
                ("subgoal", subgoals),
                ("state", finals),
                ("success_prob", probs),
                ("q", q),
                ("value", values),
                ("parent", parents),
                ("depth", torch.full((n,), depth)),
                ("pruned", pruned),
            ):
                nodes[key].append(value)
            kept = ~pruned
            if self.reached is not None and cfg.goal_leaves:  # at the goal: a leaf
                achieved = finals[:, ObservationLayout.OBJECT_POS].numpy()  # NaN where pruned
                kept &= ~torch.as_tensor(self.reached(achieved, task_goals.numpy()))
            open_ids, open_states, open_values = ids[kept], finals[kept], values[kept]
        arrays = {key: torch.cat(values).numpy() for key, values in nodes.items()}
        return self._finish(arrays, goal_t.numpy())

    def _sample_skills(self, states: torch.Tensor) -> torch.Tensor:
        n = len(states)
        if self.config.availability == "any":
            return torch.randint(len(self.skills), (n,), generator=self.generator)
        holding = holds_object(states)
        allowed = torch.tensor(
            [
                [name == "transfer" for name in self.names],
                [name != "transfer" for name in self.names],
            ]
        )[torch.where(holding, 0, 1)].float()
        allowed[allowed.sum(1) == 0] = 1.0  # a skill set without the allowed skills: any
        return torch.multinomial(allowed, 1, generator=self.generator).squeeze(1)

    def _finish(self, arrays: dict[str, np.ndarray], goal: np.ndarray) -> SearchTree:
        cfg = self.config
        n = len(arrays["parent"])
        kept = ~arrays["pruned"]
        has_kept_child = np.zeros(n, bool)
        has_kept_child[arrays["parent"][1:][kept[1:]]] = True
        leaves = kept & ~has_kept_child
        leaves[0] = False
        distance = np.linalg.norm(arrays["state"][:, ObservationLayout.OBJECT_POS] - goal, axis=1)
        utility = np.where(leaves, arrays["value"] - cfg.final_weight * distance, np.nan)
        path: list[int] = []
        if leaves.any():
            leaf_ids = np.flatnonzero(leaves)
            leaf = (
                leaf_ids[-1]
                if cfg.choose == "last_leaf"
                else leaf_ids[np.nanargmax(utility[leaf_ids])]
            )
            node = int(leaf)
            while node > 0:
                path.append(node)
                node = int(arrays["parent"][node])
        return SearchTree(
            skill_names=self.names,
            goal=goal,
            utility=utility.astype(np.float32),
            path=np.array(path[::-1], dtype=np.int64),
            **arrays,
        )


def holds_object(states: torch.Tensor) -> torch.Tensor:
    """Whether the object is between the closed fingers, read off task observations (the
    rule of ``workbench.envs.phases.held``)."""
    return torch.as_tensor(held(states.numpy()))

"""HERLASE exploration (paper Algorithm 1): act with a skill chosen by look-ahead search.

At every step of each env a draw wins with probability eps (linear from ``eps_start`` to
``eps_end`` over training). On a winning step the env's running skill acts; with none running
(and the task's goal not reached) the explorer first plans from the current state and hands
the env to the first skill of the chosen path. On a losing step the env gets the current
policy's action plus HER's action noise, while the skill's call goes on. A call ends when its
skill terminates (sub-goal reached, its step limit, or the task's goal reached), checked after
every step whoever acted, its steps counted where it acted (as the authors' training loop
counts ``num_skill_steps``) or, with ``call_steps="since_start"``, every step since it began;
the trainer's episode end drops it too. ``handover="per_call"``
draws only while no skill runs and lets a chosen skill act on every step of its call. Either
way the trainer stores the executed primitive actions in the HER buffer.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from workbench.envs.robot import ObservationLayout
from workbench.methods.her.explorer import ActionNoiseExplorer
from workbench.methods.herlase.config import LookaheadConfig
from workbench.models.fit import refine_skill_model
from workbench.rl.explorer import Explorer, Policy
from workbench.rl.rollouts import POLICY
from workbench.search.lookahead import LookaheadSearch
from workbench.search.tree import SearchTree
from workbench.skills.skill import Skill

if TYPE_CHECKING:
    from workbench.methods.spec import MethodRun
    from workbench.rl.ddpg import DDPGAgent
    from workbench.rl.vec_env import LockstepGoalEnvs

TaskSuccess = Callable[[np.ndarray, np.ndarray], np.ndarray]
CALL_FIELDS = ("start", "subgoal", "final", "success")  # the fields refine_skill_model reads


@dataclass
class _Running:
    """The skill an env is handed to, and what the search predicted it would reach."""

    skill: int
    subgoal: np.ndarray
    predicted: np.ndarray
    start: np.ndarray
    steps: int = 0


@dataclass
class _Counters:
    skill_steps: int = 0
    steps: int = 0
    plans: int = 0
    plan_seconds: float = 0.0
    nodes: int = 0
    pruned: int = 0
    object_errors: list[float] = field(default_factory=list)
    gripper_errors: list[float] = field(default_factory=list)
    calls: Counter[str] = field(default_factory=Counter)  # finished, per skill
    calls_reached: Counter[str] = field(default_factory=Counter)  # of those, sub-goal reached
    refits: int = 0


class LookaheadExplorer(Explorer):
    def __init__(
        self,
        search: LookaheadSearch,
        config: LookaheadConfig,
        noise: ActionNoiseExplorer,
        task_success: TaskSuccess,
        rng: np.random.Generator,
        episodes_per_epoch: int,
    ) -> None:
        self.search, self.config, self.noise = search, config, noise
        self.task_success = task_success
        self.rng = rng
        self.running: dict[int, _Running] = {}
        self.counters = _Counters()
        self.new_trees: list[tuple[int, SearchTree]] = []
        self.last_labels: list[str] = []
        self.episodes_per_epoch = episodes_per_epoch
        # per skill: its latest executed calls (start, sub-goal, final state, sub-goal
        # reached) and how many finished since its models were last refitted
        self.calls = [self._call_buffer() for _ in search.skills] if config.refit else []
        self.calls_since_refit = [0] * len(search.skills)

    def _call_buffer(self, rows: dict[str, np.ndarray] | None = None) -> dict[str, deque]:
        assert self.config.refit is not None, "only refitting keeps the calls"
        capacity = self.config.refit.capacity
        return {key: deque((rows or {}).get(key, ()), maxlen=capacity) for key in CALL_FIELDS}

    def epsilon(self, progress: float) -> float:
        cfg = self.config
        return cfg.eps_start + (cfg.eps_end - cfg.eps_start) * min(max(progress, 0.0), 1.0)

    def start_episodes(self, env_indices: np.ndarray) -> None:
        for index in env_indices:
            self._finish(int(index), None)

    def act(
        self, observations: dict[str, np.ndarray], policy: Policy, progress: float
    ) -> np.ndarray:
        obs, goals = observations["observation"], observations["desired_goal"]
        reached = self.task_success(observations["achieved_goal"], goals)
        for env in list(self.running):  # after every step, whoever acted
            running = self.running[env]
            skill = self.search.skills[running.skill]
            if self._stops(skill, running, obs[env], reached[env]):
                self._finish(env, obs[env])
        acting = self._skill_turns(obs, goals, reached, self.epsilon(progress))
        actions = self.noise.act(observations, policy, progress)
        with self.clock.part("act/skills"):
            for env in acting:
                running = self.running[env]
                skill = self.search.skills[running.skill]
                actions[env] = skill.act(obs[env][None], running.subgoal[None])[0]
                if self.config.call_steps == "skill_acted":
                    running.steps += 1  # the authors' count: the steps its skill acted
        if self.config.call_steps == "since_start":
            for running in self.running.values():  # every step since it began
                running.steps += 1
        if acting:
            self.noise.replaced(acting)
        self.counters.skill_steps += len(acting)
        self.counters.steps += len(obs)
        names = self.search.names
        self.last_labels = [
            names[self.running[env].skill] if env in acting else POLICY for env in range(len(obs))
        ]
        return actions

    def _skill_turns(
        self, obs: np.ndarray, goals: np.ndarray, reached: np.ndarray, eps: float
    ) -> list[int]:
        """The envs whose running skill acts this step, after starting the searches due."""
        if self.config.handover == "per_call":  # eps drawn only where no skill runs
            for env in range(len(obs)):
                if env not in self.running and not reached[env] and self.rng.random() < eps:
                    self._plan(env, obs[env], goals[env])
            return list(self.running)
        wins = self.rng.random(len(obs)) < eps  # Algorithm 1: a draw per env and step
        for won in np.flatnonzero(wins):
            if int(won) not in self.running and not reached[won]:
                self._plan(int(won), obs[won], goals[won])
        return [env for env in self.running if wins[env]]

    def _stops(self, skill: Skill, running: _Running, obs: np.ndarray, reached: bool) -> bool:
        if self.config.commit is not None:
            return running.steps >= self.config.commit
        return bool(
            skill.terminated(obs, running.subgoal, np.asarray(running.steps), np.asarray(reached))
        )

    def _plan(self, env: int, state: np.ndarray, goal: np.ndarray) -> None:
        started = time.perf_counter()
        with self.clock.part("act/search"):
            tree = self.search.plan(state, goal)
        self.counters.plan_seconds += time.perf_counter() - started
        self.counters.plans += 1
        self.counters.nodes += len(tree) - 1
        self.counters.pruned += int(tree.pruned.sum())
        self.new_trees.append((env, tree))
        first = tree.first_step
        if first is None:
            return
        name, subgoal, predicted = first
        self.running[env] = _Running(self.search.names.index(name), subgoal, predicted, state)

    def _finish(self, env: int, reached_state: np.ndarray | None) -> None:
        running = self.running.pop(env, None)
        if running is None or reached_state is None:
            return
        for part, errors in (
            (ObservationLayout.OBJECT_POS, self.counters.object_errors),
            (ObservationLayout.GRIP_POS, self.counters.gripper_errors),
        ):
            errors.append(float(np.linalg.norm(running.predicted[part] - reached_state[part])))
        skill = self.search.skills[running.skill]
        reached = bool(skill.reached(reached_state[None], running.subgoal[None])[0])
        self.counters.calls[skill.name] += 1
        self.counters.calls_reached[skill.name] += reached
        if self.config.refit is not None:
            self._record_call(running, reached_state, reached)

    def _record_call(self, running: _Running, final: np.ndarray, reached: bool) -> None:
        """Keep a finished call as a record like those T and u were fitted on (a call the
        task's goal cut short is not one); refit the skill's models every ``every_calls``."""
        skill = self.search.skills[running.skill]
        if not reached and running.steps < skill.spec.step_limit:
            return
        refit, calls = self.config.refit, self.calls[running.skill]
        assert refit is not None, "only refitting keeps the calls"
        for key, value in zip(
            CALL_FIELDS, (running.start, running.subgoal, final, float(reached)), strict=True
        ):
            calls[key].append(value)
        self.calls_since_refit[running.skill] += 1
        if self.calls_since_refit[running.skill] >= refit.every_calls:
            records = {key: np.asarray(values, np.float32) for key, values in calls.items()}
            refine_skill_model(
                self.search.models[running.skill],
                records,
                refit.steps,
                refit.batch_size,
                refit.lr,
                self.rng,
            )
            self.search.refresh_model(running.skill)
            self.calls_since_refit[running.skill] = 0
            self.counters.refits += 1

    def metrics(self) -> dict[str, float]:
        c = self.counters
        metrics = {
            **self.noise.metrics(),
            "explore/skill_step_fraction": c.skill_steps / max(c.steps, 1),
            "explore/plans": float(c.plans),
            "explore/plan_ms": 1000.0 * c.plan_seconds / max(c.plans, 1),
            "explore/plan_s_per_episode": c.plan_seconds / self.episodes_per_epoch,
            "explore/tree_nodes": c.nodes / max(c.plans, 1),
            "explore/pruned_fraction": c.pruned / max(c.nodes, 1),
        }
        if self.config.refit is not None:
            metrics["explore/refits"] = float(c.refits)
        for name, calls in c.calls.items():
            metrics[f"explore/calls/{name}"] = float(calls)
            metrics[f"explore/call_reached/{name}"] = c.calls_reached[name] / calls
        if c.object_errors:
            metrics["explore/model_error_object_m"] = float(np.mean(c.object_errors))
            metrics["explore/model_error_gripper_m"] = float(np.mean(c.gripper_errors))
        self.counters = _Counters()
        return metrics

    def labels(self) -> list[str]:
        return self.last_labels

    def take_trees(self) -> list[tuple[int, SearchTree]]:
        trees, self.new_trees = self.new_trees, []
        return trees

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {"generator": self.search.generator.get_state()}
        if self.config.refit is not None:  # the refitted models and what they are fitted on
            state["models"] = [model.state_dict() for model in self.search.models]
            state["calls"] = [
                {key: torch.as_tensor(np.asarray(v, np.float32)) for key, v in calls.items()}
                for calls in self.calls
            ]
            state["calls_since_refit"] = list(self.calls_since_refit)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.search.generator.set_state(state["generator"])
        if "models" in state:
            for index, (model, weights) in enumerate(
                zip(self.search.models, state["models"], strict=True)
            ):
                model.load_state_dict(weights)
                self.search.refresh_model(index)
            self.calls = [
                self._call_buffer({key: values.numpy() for key, values in calls.items()})
                for calls in state["calls"]
            ]
            self.calls_since_refit = list(state["calls_since_refit"])


def task_success_test(compute_reward, info_keys: tuple[str, ...]) -> TaskSuccess:
    """ "Task goal reached" from goals alone: a success test's extra conditions (contact with B
    when stacking) are taken as met, so that the skill stops at the goal position."""

    def reached(achieved: np.ndarray, goals: np.ndarray) -> np.ndarray:
        info = {key: np.ones(len(goals), np.float32) for key in info_keys}
        return np.asarray(compute_reward(achieved, goals, info)) == 0

    return reached


def explorer_for_run(
    run: MethodRun, envs: LockstepGoalEnvs, agent: DDPGAgent, rng: np.random.Generator
) -> LookaheadExplorer:
    """HERLASE's explorer of a task run (``METHODS["herlase"]``): look-ahead search over the
    run's skill set of its library, HER's action noise between the skills' calls."""
    skills, skill_set = run.skill_library()
    lookahead, train = run.section(LookaheadConfig), run.spec.train
    chosen, models = skills.select(skill_set)
    reached = task_success_test(envs.compute_reward, envs.info_keys)
    search = LookaheadSearch(
        chosen, models, lookahead.search, torch.Generator().manual_seed(run.spec.seed), reached
    )
    return LookaheadExplorer(
        search,
        lookahead,
        ActionNoiseExplorer(train.noise, envs.action_dim, rng),
        reached,
        rng,
        train.episodes_per_epoch,
    )

"""What HERLASE's look-ahead exploration reaches from a task's starts, with a skill library.

The run's explorer (its search, skill set and hand-over) acts from seeded starts at a chosen
point of the run's schedule (``progress`` 0: eps at its start, the first epoch's), the task
policy untrained, as in a run's first episodes. It reports, per skill, how many calls the
searches made and the fraction that reached their sub-goal, and per episode whether the
object was reached, held, lifted and the task solved (at some step, and at the end). It
answers in minutes what a library's fitted models are worth inside the task, where a training
run takes an hour: two libraries (or one library with one skill's files swapped) compared on
the same starts.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from workbench.envs.phases import PHASES, episode_phases
from workbench.machine import one_torch_thread
from workbench.methods.herlase.explorer import explorer_for_run
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.vec_env import LockstepGoalEnvs
from workbench.run_config import TaskRunConfig
from workbench.skills.loaded import SkillLibrary

START_SEEDS = 5000  # the episodes' start seeds count up from here, apart from the runs' own


def explore_from_starts(
    run: TaskRunConfig, library: SkillLibrary, episodes: int, progress: float
) -> dict[str, Any]:
    """Per skill, its calls and their sub-goal success; per episode, the phases reached."""
    with one_torch_thread():
        torch.manual_seed(run.seed)  # the untrained task policy between the skills' calls
        envs = LockstepGoalEnvs(run.env, 1, run.seed, env_kwargs=run.env_kwargs)
        train = run.train.model_copy(update={"n_envs": 1, "episodes_per_epoch": episodes})
        agent = DDPGAgent(envs.obs_dim, envs.goal_dim, envs.action_dim, train.network, train.ddpg)
        explorer = explorer_for_run(
            run.model_copy(update={"train": train}).method_run(library),
            envs,
            agent,
            np.random.default_rng(run.seed),
        )
        observations, solved = [], []
        for episode in range(episodes):
            obs = envs.reset([START_SEEDS + episode])
            explorer.start_episodes(np.arange(1))
            states, steps_solved = [obs["observation"][0]], []
            for _ in range(envs.horizon):
                obs, success, _ = envs.step(explorer.act(obs, agent.act, progress))
                states.append(obs["observation"][0])
                steps_solved.append(bool(success[0]))
            observations.append(states)
            solved.append(steps_solved)
        envs.close()
    metrics = explorer.metrics()
    phases = episode_phases(np.array(observations), np.array(solved))
    skills = {
        key.removeprefix("explore/calls/"): {
            "calls": int(calls),
            "reached_subgoal": metrics[key.replace("/calls/", "/call_reached/")],
        }
        for key, calls in metrics.items()
        if key.startswith("explore/calls/")
    }
    return {
        "episodes": episodes,
        "progress": progress,
        "skill_step_fraction": metrics["explore/skill_step_fraction"],
        "searches_per_episode": metrics["explore/plans"] / episodes,
        "skills": skills,
        "episodes_that": {name: float(np.mean(phases[name])) for name in PHASES},
    }

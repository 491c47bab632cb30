"""Cost of look-ahead exploration: planning time per episode against the branching factor.

Episodes of a task are run with epsilon-greedy action noise and with HERLASE planning at every
opportunity (eps = 1: whenever no skill is running), on the fitted skill library; both act with
the same untrained task policy, so the difference is the search and the skills' networks. The
two alternate episode by episode, each from the same start state (two envs seeded alike), so
that a drift of the machine's speed reaches both and the ratio compares like with like. The
paper's serial search took 17, 71 and 286 s per 50-step episode at B = 5, 10, 15.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from workbench.machine import one_torch_thread
from workbench.methods import METHODS
from workbench.methods.herlase.config import LookaheadConfig
from workbench.methods.spec import ExplorerBuilder
from workbench.rl.config import TrainConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.explorer import Explorer
from workbench.rl.vec_env import LockstepGoalEnvs
from workbench.run_config import TaskRunConfig
from workbench.search.config import SearchConfig
from workbench.skills.loaded import SkillLibrary

PAPER_SECONDS_PER_EPISODE = {5: 17, 10: 71, 15: 286}


def bench_search(
    library: SkillLibrary,
    env_id: str,
    branching_factors: list[int],
    search: SearchConfig,
    episodes: int,
    seed: int = 0,
) -> dict[str, Any]:
    """Per branching factor: planning seconds per episode, tree sizes, nodes per second and
    the HERLASE episode's time against an epsilon-greedy one's (``_branching_row``)."""
    with one_torch_thread():
        rows = {
            str(branching): _branching_row(
                library,
                env_id,
                search.model_copy(update={"branching_factor": branching}),
                episodes,
                seed,
            )
            for branching in branching_factors
        }
    return {
        "env": env_id,
        "horizon": gym.spec(env_id).max_episode_steps,
        "episodes": episodes,
        "device": search.device,
        "branching": rows,
        "paper": PAPER_SECONDS_PER_EPISODE,
    }


def _branching_row(
    library: SkillLibrary, env_id: str, search: SearchConfig, episodes: int, seed: int
) -> dict[str, float | None]:
    """One branching factor's figures: epsilon-greedy and HERLASE episodes alternating."""
    torch.manual_seed(seed)  # the task policy both act with
    noise_envs, search_envs = (LockstepGoalEnvs(env_id, 1, seed) for _ in range(2))
    # per-episode figures of the explorer's metrics are per "epoch" of these episodes
    train = TrainConfig(n_envs=1, episodes_per_epoch=episodes)
    dims = noise_envs.obs_dim, noise_envs.goal_dim, noise_envs.action_dim
    agent = DDPGAgent(*dims, train.network, train.ddpg)
    rng = np.random.default_rng(seed)
    # the sections are the registry's fields, so they go in by name
    sections = {"lookahead": LookaheadConfig(eps_start=1.0, eps_end=1.0, search=search)}
    noise, planner = (
        _explorer_of(method)(
            TaskRunConfig(env=env_id, method=method, seed=seed, train=train, **sections).method_run(
                library
            ),
            envs,
            agent,
            rng,
        )
        for method, envs in (("her", noise_envs), ("herlase", search_envs))
    )
    noise_s = search_s = 0.0
    for _ in range(episodes):
        noise_s += _episode_seconds(noise, noise_envs, agent)
        search_s += _episode_seconds(planner, search_envs, agent)
    noise_envs.close()
    search_envs.close()
    metrics = planner.metrics()
    plan_s = metrics["explore/plan_s_per_episode"]
    nodes = metrics["explore/tree_nodes"] * metrics["explore/plans"]
    return {
        "branching_factor": search.branching_factor,
        "max_height": search.max_height,
        "seconds_per_episode": plan_s,
        "episode_seconds": search_s / episodes,
        "epsilon_greedy_episode_seconds": noise_s / episodes,
        "nodes_per_search": metrics["explore/tree_nodes"],
        "searches_per_episode": metrics["explore/plans"] / episodes,
        "pruned_fraction": metrics["explore/pruned_fraction"],
        "nodes_per_second": nodes / max(plan_s * episodes, 1e-12),
        "episode_ratio": search_s / noise_s,
        "paper_seconds_per_episode": PAPER_SECONDS_PER_EPISODE.get(search.branching_factor),
    }


def _explorer_of(method: str) -> ExplorerBuilder:
    builder = METHODS[method].explorer
    assert builder is not None, f"{method} explores through no explorer"
    return builder


def _episode_seconds(explorer: Explorer, envs: LockstepGoalEnvs, agent: DDPGAgent) -> float:
    """Wall time of one episode with ``explorer``."""
    started = time.perf_counter()
    obs = envs.reset()
    explorer.start_episodes(np.arange(len(envs)))
    for _ in range(envs.horizon):
        obs, _, _ = envs.step(explorer.act(obs, agent.act, 0.0))
    return time.perf_counter() - started

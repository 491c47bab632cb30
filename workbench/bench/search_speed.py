"""Cost of look-ahead exploration: planning time per episode against the branching factor.

Episodes of a task are run with epsilon-greedy action noise and with HERLASE planning at every
opportunity (eps = 1: whenever no skill is running), on the fitted skill library; both act with
the same untrained task policy, so the difference is the search and the skills' networks. The
paper's serial search took 17, 71 and 286 s per 50-step episode at B = 5, 10, 15.
"""

from __future__ import annotations

import time

import numpy as np

from workbench.bench.machine import one_torch_thread
from workbench.explore.base import Explorer
from workbench.explore.config import LookaheadConfig
from workbench.explore.make import make_explorer
from workbench.rl.config import TrainConfig
from workbench.rl.ddpg import DDPGAgent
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
) -> dict[str, object]:

    with one_torch_thread():
        envs = LockstepGoalEnvs(env_id, 1, seed)
        # per-episode figures of the explorer's metrics are per "epoch" of these episodes
        train = TrainConfig(n_envs=1, episodes_per_epoch=episodes)
        agent = DDPGAgent(envs.obs_dim, envs.goal_dim, envs.action_dim, train.network, train.ddpg)
        rng = np.random.default_rng(seed)

        def explorer_for(method: str, branching: int = 1) -> Explorer:
            lookahead = LookaheadConfig(
                eps_start=1.0,
                eps_end=1.0,
                search=search.model_copy(update={"branching_factor": branching}),
            )
            run = TaskRunConfig(
                env=env_id, method=method, seed=seed, train=train, lookahead=lookahead
            )
            return make_explorer(run, envs, agent, rng, library)

        noise_s = _episode_seconds(explorer_for("her"), envs, agent, episodes)[0]
        rows: dict[str, dict[str, float]] = {}
        for branching in branching_factors:
            explorer = explorer_for("herlase", branching)
            seconds, metrics = _episode_seconds(explorer, envs, agent, episodes)
            rows[str(branching)] = {
                "branching_factor": branching,
                "max_height": search.max_height,
                "seconds_per_episode": metrics["explore/plan_s_per_episode"],
                "episode_seconds": seconds,
                "nodes_per_search": metrics["explore/tree_nodes"],
                "searches_per_episode": metrics["explore/plans"] / episodes,
                "pruned_fraction": metrics["explore/pruned_fraction"],
                "episode_ratio": seconds / noise_s,
                "paper_seconds_per_episode": PAPER_SECONDS_PER_EPISODE.get(branching),
            }
        envs.close()
    return {
        "env": env_id,
        "horizon": envs.horizon,
        "episodes": episodes,
        "epsilon_greedy_episode_seconds": noise_s,
        "branching": rows,
        "paper": PAPER_SECONDS_PER_EPISODE,
    }


def _episode_seconds(
    explorer: Explorer, envs: LockstepGoalEnvs, agent: DDPGAgent, episodes: int
) -> tuple[float, dict[str, float]]:
    """Mean wall time of an episode with ``explorer``, and its metrics over the episodes."""
    started = time.perf_counter()
    for _ in range(episodes):
        obs = envs.reset()
        explorer.start_episodes(np.arange(len(envs)))
        for _ in range(envs.horizon):
            obs, _, _ = envs.step(explorer.act(obs, agent.act, 0.0))
    return (time.perf_counter() - started) / episodes, explorer.metrics()

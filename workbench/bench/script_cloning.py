"""Can the task policy's network represent the table-start solution at all? Its actor, trained
by behaviour cloning alone on the scripted controller's table-start episodes (the task's test
oracle, which solves them from the goal observation), then run from fresh table starts.

If the cloned actor solves them, the inputs and the network suffice, and what the
reinforcement learner misses is the credit assignment; if it does not, the approach is hard to
represent (or to imitate without the states its own errors lead to).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from workbench.envs.goal_env import scripted_controller
from workbench.envs.phases import REACHED_DISTANCE, closest_approach
from workbench.machine import one_torch_thread
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.trainer import evaluate
from workbench.rl.vec_env import LockstepGoalEnvs
from workbench.run_config import TaskRunConfig

DEMO_SEED = 500_000  # beside the trainer's and grasp-gap's env seeds, never equal to them
TEST_SEED = 600_000


def clone_actor(
    agent: DDPGAgent,
    obs: np.ndarray,
    goal: np.ndarray,
    action: np.ndarray,
    updates: int,
    batch_size: int,
    run: TaskRunConfig,
) -> list[float]:
    """Fit ``agent``'s normalisers and actor to (obs, goal) -> action by squared error alone,
    ``updates`` Adam steps at the run's actor learning rate; the loss of each step."""
    agent.obs_norm.update(obs)
    agent.goal_norm.update(goal)
    optimiser = torch.optim.Adam(agent.actor.parameters(), lr=run.train.ddpg.actor_lr)
    rng = np.random.default_rng(run.seed)
    target = torch.as_tensor(action, dtype=torch.float32)
    losses = []
    for _ in range(updates):
        pick = rng.integers(0, len(obs), batch_size)
        predicted = agent.actor(agent.inputs(obs[pick], goal[pick]))
        loss = (predicted - target[pick]).square().sum(-1).mean()
        optimiser.zero_grad(set_to_none=False)  # the actor's gradients are views (flatten)
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    return losses


def script_cloning(
    run: TaskRunConfig,
    demo_episodes: int = 200,
    updates: int = 5000,
    batch_size: int = 256,
    episodes: int = 40,
) -> dict[str, Any]:
    """Clone the scripted controller on ``demo_episodes`` table starts of ``run``'s task with
    ``updates`` Adam steps on the actor (the run's network and learning rate), then measure."""
    with one_torch_thread():
        torch.manual_seed(run.seed)
        envs = table_start_envs(run, DEMO_SEED)
        controller = scripted_controller(envs.reference)
        observations, goals, actions, solved = [], [], [], []
        for _ in range(max(1, demo_episodes // len(envs))):
            obs = envs.reset()
            for _ in range(envs.horizon):
                act = np.stack(
                    [
                        controller({"observation": o, "desired_goal": g})
                        for o, g in zip(obs["observation"], obs["desired_goal"], strict=True)
                    ]
                )
                observations.append(obs["observation"])
                goals.append(obs["desired_goal"])
                actions.append(act)
                obs, success, _ = envs.step(act)
            solved.append(success)
        envs.close()
        agent = DDPGAgent(
            envs.obs_dim, envs.goal_dim, envs.action_dim, run.train.network, run.train.ddpg
        )
        demo_obs, demo_goal, demo_action = (
            np.concatenate(part) for part in (observations, goals, actions)
        )
        losses = clone_actor(agent, demo_obs, demo_goal, demo_action, updates, batch_size, run)
        table = table_start_success(agent, run, episodes)
    return {
        "demo_episodes": len(solved) * len(envs),
        "demo_success": float(np.concatenate(solved).mean()),
        "demo_steps": len(demo_obs),
        "updates": updates,
        "loss_first_100": float(np.mean(losses[:100])),
        "loss_last_100": float(np.mean(losses[-100:])),
        **table,
    }


def table_start_envs(run: TaskRunConfig, seed_offset: int) -> LockstepGoalEnvs:
    """Two in-process envs of ``run``'s task that start every episode on the table."""
    kwargs = {**run.env_kwargs, "in_hand_probability": 0.0}
    return LockstepGoalEnvs(run.env, 2, run.seed * 1000 + seed_offset, env_kwargs=kwargs)


def table_start_success(agent: DDPGAgent, run: TaskRunConfig, episodes: int) -> dict[str, Any]:
    """The deterministic policy from ``episodes`` fresh table starts: success, the fraction
    that reached the object, the median closest approach."""
    test = table_start_envs(run, TEST_SEED)
    seen: list[dict[str, np.ndarray]] = []
    success_rate = evaluate(agent, test, episodes, seen)[0]
    test.close()
    approach = closest_approach(np.stack([episode["observation"] for episode in seen]))
    return {
        "table_success": success_rate,
        "reached": float((approach < REACHED_DISTANCE).mean()),
        "closest_approach_m": float(np.median(approach)),
        "episodes": episodes,
    }

"""The grasp gap, measured: what stops a task policy from learning the table starts its
exploration solves. One training run of a profile's task run (in memory, not cached), then one
number per hypothesis:

- **data**: how many table-start episodes in the replay buffer lift the object, and solve the
  task, per epoch, beside the share of steps the skills executed (the epsilon schedule);
- **values and actions**: on the grasp states of those episodes (fingers open around the
  object resting on the table, the executed action closing them), how often the learned policy
  closes too, and the critic's Q of the executed action against the policy's own;
- **relabelling**: the share of the relabelled transitions drawn from table starts whose goal
  was reached before the step was taken (the object rests where the goal is: reward 0 whatever
  the action), and the critic's value of table-start states that never lifted the object,
  with their desired goals, against the discounted return they then got;
- **the exploration's successes as demonstrations**: a fresh actor cloned from the buffer's
  solved episodes alone (every step towards the goal each was given, no reinforcement
  loss), from table starts, beside the scripted controller's clone (``workbench bench clone``);
- **updates**: the success from table starts and from in-hand starts, and the critic's value
  of the unlifted table-start states, before and after ``offline_factor`` times the run's
  updates on the final buffer, with no new data;
- **start distribution**: those two successes are the split the test variant mixes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from workbench.bench.script_cloning import clone_actor, table_start_success
from workbench.envs import phases
from workbench.envs.robot import ObservationLayout
from workbench.machine import one_torch_thread
from workbench.methods import train
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.her_buffer import HerReplayBuffer
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.trainer import evaluate
from workbench.rl.vec_env import LockstepGoalEnvs
from workbench.run_config import TaskRunConfig
from workbench.skills.loaded import SkillLibrary

TABLE_START = 0.08  # object this far from the grip site at the start: on the table (measured
# on resets: in-hand starts 0.1-3.3 cm, table starts 14-40 cm)
AROUND = 0.02  # gripper this close to the object: around it
OPEN = 0.03  # each finger opened further than the block's half-width (0.025): open


def grasp_gap(
    run: TaskRunConfig,
    skills: SkillLibrary | None,
    on_epoch: Callable[[int, dict[str, float]], None],
    offline_factor: float = 10.0,
    episodes: int = 40,
) -> dict[str, Any]:
    """Train ``run``, then measure the hypotheses above on its buffer and policy."""
    with one_torch_thread():
        epochs: list[dict[str, float]] = []

        def record(epoch: int, metrics: dict[str, float]) -> None:
            epochs.append(metrics)
            on_epoch(epoch, metrics)

        ctx = InMemoryContext(record)
        summary = train(run, ctx, skills).summary
        state = ctx.checkpoint
        assert state is not None and "buffer" in state, "grasp_gap needs train.save_buffer"
        envs = LockstepGoalEnvs(run.env, 2, run.seed * 1000 + 300_000, env_kwargs=run.env_kwargs)
        obs_dim, goal_dim, action_dim = state["dims"]
        agent = DDPGAgent(obs_dim, goal_dim, action_dim, run.train.network, run.train.ddpg)
        agent.load_state_dict(state["agent"])
        buffer = HerReplayBuffer.for_envs(len(state["buffer"]["obs"]), envs, run.train.her)
        buffer.load_state_dict(state["buffer"])
        envs.close()
        data = _data(buffer, run.train.episodes_per_epoch, epochs)
        grasps = _grasp_states(buffer, agent)
        relabelling = _relabelling(buffer, agent, run.train.ddpg.gamma, rng_seed=run.seed + 5)
        solved_clone = _solved_cloning(buffer, run, episodes)
        before = _split_success(agent, run, episodes)
        updates = int(offline_factor * run.train.epochs * run.train.cycles)
        rng = np.random.default_rng(run.seed + 7)
        for _ in range(updates):
            for _ in range(run.train.updates_per_cycle):
                agent.update(buffer.sample(run.train.ddpg.batch_size, rng))
            agent.end_cycle()
        after = _split_success(agent, run, episodes)
        critic_after = _relabelling(buffer, agent, run.train.ddpg.gamma, rng_seed=run.seed + 5)
    return {
        "summary": summary,
        "data": data,
        "grasp_states": grasps,
        "relabelling": relabelling,
        "solved_episodes_cloned": solved_clone,
        "updates": {
            "offline_updates": updates * run.train.updates_per_cycle,
            "run_updates": run.train.epochs * run.train.cycles * run.train.updates_per_cycle,
            "success_before": before,
            "success_after_offline": after,
            "critic_q_unlifted_after_offline": critic_after.get("critic_q_unlifted", 0.0),
        },
    }


def _table_starts(buffer: HerReplayBuffer) -> np.ndarray:
    n = buffer.size
    gap = np.linalg.norm(buffer.obs[:n, 0, ObservationLayout.OBJECT_REL], axis=-1)
    return gap >= TABLE_START


def _data(
    buffer: HerReplayBuffer, episodes_per_epoch: int, epochs: list[dict[str, float]]
) -> dict[str, Any]:
    """Per epoch: table starts, and the fractions of them that lift the object and solve."""
    n = buffer.size
    table = _table_starts(buffer)
    lifted = phases.lifted(buffer.obs[:n])
    solved = buffer.solved_episodes()
    epoch_of = np.arange(n) // episodes_per_epoch
    rows = []
    for epoch in range(int(epoch_of.max()) + 1):
        mine = (epoch_of == epoch) & table
        rows.append(
            {
                "epoch": epoch + 1,
                "table_starts": int(mine.sum()),
                "lifted_fraction": float(lifted[mine].mean()) if mine.any() else 0.0,
                "solved_fraction": float(solved[mine].mean()) if mine.any() else 0.0,
                "skill_step_fraction": epochs[epoch].get("explore/skill_step_fraction", 0.0),
                "test_success": epochs[epoch]["test/success_rate"],
            }
        )
    return {
        "episodes": int(n),
        "table_starts": int(table.sum()),
        "table_starts_lifted": int((table & lifted).sum()),
        "table_starts_solved": int((table & solved).sum()),
        "skill_steps_of_table_starts": int(buffer.marked[:n][table].sum()),
        "per_epoch": rows,
    }


@torch.inference_mode()
def _grasp_states(buffer: HerReplayBuffer, agent: DDPGAgent) -> dict[str, float]:
    """The steps of lifting table-start episodes where the executed action closed the open
    fingers around the resting object: does the policy close too, and which does Q prefer?"""
    n = buffer.size
    obs, action, goal = buffer.obs[:n, :-1], buffer.action[:n], buffer.goal[:n]
    height = buffer.obs[:n, :, ObservationLayout.OBJECT_POS][..., 2]
    episodes = _table_starts(buffer) & phases.lifted(buffer.obs[:n])
    around = np.linalg.norm(obs[..., ObservationLayout.OBJECT_REL], axis=-1) < AROUND
    open_fingers = obs[..., ObservationLayout.FINGERS].mean(-1) > OPEN
    resting = (height[:, :-1] - height[:, :1]) < 0.005
    closing = action[..., 3] < 0
    mask = episodes[:, None] & around & open_fingers & resting & closing
    if not mask.any():
        return {"states": 0.0}
    s, g, a = obs[mask], goal[mask], action[mask]
    policy = agent.act(s, g)
    q_executed = agent.q_value(s, g, a)
    q_policy = agent.q_value(s, g, policy)
    return {
        "states": float(mask.sum()),
        "policy_closes_fraction": float((policy[:, 3] < 0).mean()),
        "q_executed": float(q_executed.mean()),
        "q_policy": float(q_policy.mean()),
        "q_prefers_executed_fraction": float((q_executed > q_policy).mean()),
    }


@torch.inference_mode()
def _relabelling(
    buffer: HerReplayBuffer, agent: DDPGAgent, gamma: float, rng_seed: int, samples: int = 20_000
) -> dict[str, float]:
    """What HER's samples from table starts teach: how many are rewarded because the goal was
    already reached before the step (trivially), and how optimistic the critic is there."""
    rng = np.random.default_rng(rng_seed)
    n, horizon = buffer.size, buffer.horizon
    table = np.flatnonzero(_table_starts(buffer))
    if not len(table):
        return {"samples": 0.0}
    episodes = rng.choice(table, samples)
    steps = rng.integers(0, horizon, samples)
    batch = buffer.relabel(
        buffer.obs, buffer.achieved, buffer.goal, buffer.action, buffer.info, episodes, rng, steps
    )
    info = {key: values[episodes, steps] for key, values in buffer.info.items()}
    trivial = buffer.reward_fn(buffer.achieved[episodes, steps], batch.goal, info) == 0
    rewarded = batch.reward == 0
    # the critic on table starts that never lifted, with their own goals, against the return
    failed = ~phases.lifted(buffer.obs[:n])[episodes]
    obs, goal = buffer.obs[episodes, steps], buffer.goal[episodes, steps]
    q = agent.q_value(obs[failed], goal[failed], agent.act(obs[failed], goal[failed]))
    goal_dim = buffer.goal.shape[-1]
    rewards = buffer.reward_fn(
        buffer.achieved[table, 1:].reshape(-1, goal_dim),
        buffer.goal[table].reshape(-1, goal_dim),
        {key: values[table].reshape(-1) for key, values in buffer.info.items()},
    ).reshape(len(table), horizon)
    to_go = np.zeros_like(rewards)  # discounted return from each step to the episode's end
    for t in reversed(range(horizon)):
        to_go[:, t] = rewards[:, t] + gamma * (to_go[:, t + 1] if t + 1 < horizon else 0.0)
    realized = to_go[np.searchsorted(table, episodes[failed]), steps[failed]]
    return {
        "samples": float(samples),
        "rewarded_fraction": float(rewarded.mean()),
        "trivially_rewarded_fraction": float((rewarded & trivial).mean()),
        "trivial_share_of_rewarded": float((rewarded & trivial).sum() / max(1, rewarded.sum())),
        "critic_q_unlifted": float(q.mean()) if len(q) else 0.0,
        "return_to_go_unlifted": float(realized.mean()) if len(realized) else 0.0,
    }


def _solved_cloning(
    buffer: HerReplayBuffer, run: TaskRunConfig, episodes: int, updates: int = 5000
) -> dict[str, Any]:
    """Fresh actors cloned from the steps of the buffer's solved episodes, towards their own
    goals, and nothing else: from every step, from the skill-executed ones alone and from the
    policy's alone; each then run from fresh table starts."""
    n = buffer.size
    solved = buffer.solved_episodes()
    if not solved.any():
        return {"solved_episodes": 0}
    obs, goal, action = (
        buffer.obs[:n, :-1][solved],
        buffer.goal[:n][solved],
        buffer.action[:n][solved],
    )
    marked = buffer.marked[:n][solved]
    found: dict[str, Any] = {
        "solved_episodes": int(solved.sum()),
        "solved_table_starts": int((solved & _table_starts(buffer)).sum()),
    }
    for steps, keep in (("all", np.ones_like(marked)), ("skills", marked), ("policy", ~marked)):
        agent = DDPGAgent(
            obs.shape[-1], goal.shape[-1], action.shape[-1], run.train.network, run.train.ddpg
        )
        losses = clone_actor(agent, obs[keep], goal[keep], action[keep], updates, 256, run)
        found[steps] = {
            "steps": int(keep.sum()),
            "loss_last_100": float(np.mean(losses[-100:])),
            **table_start_success(agent, run, episodes),
        }
    return found


def _split_success(agent: DDPGAgent, run: TaskRunConfig, episodes: int) -> dict[str, float]:
    """Deterministic success from table starts and from in-hand starts, on fresh seeds."""
    result = {}
    for label, probability in (("table", 0.0), ("in_hand", 1.0)):
        kwargs = {**run.env_kwargs, "in_hand_probability": probability}
        envs = LockstepGoalEnvs(run.env, 2, run.seed * 1000 + 400_000, env_kwargs=kwargs)
        result[label] = evaluate(agent, envs, episodes)[0]
        envs.close()
    return result

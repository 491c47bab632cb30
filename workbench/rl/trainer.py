"""DDPG + HER on primitive actions, explored as the run's method says (action noise, parameter
noise, HERLASE's look-ahead): the paper's training loop on ``workbench.rl.epoch_loop``'s frame.

A round is one lockstep episode per env: at each step the explorer acts (the policy, its noise,
or a skill the search chose), the envs step, and the cycle's updates run at its end (a HER batch
per gradient update, then the targets); the finished episodes go to the HER buffer and update
the normalisers. The round the loop records keeps env 0's steps with what chose each action
and the search trees planned in it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from workbench.rl.ddpg import ActorTerm, DDPGAgent
from workbench.rl.epoch_loop import EpochLoop, RunContext
from workbench.rl.explorer import Explorer
from workbench.rl.her_buffer import HerReplayBuffer
from workbench.rl.part_clock import PartClock
from workbench.rl.rollouts import POLICY, RolloutRecorder
from workbench.rl.vec_env import LockstepGoalEnvs

if TYPE_CHECKING:
    from workbench.rl.run_spec import RunSpec


MakeExplorer = Callable[[LockstepGoalEnvs, DDPGAgent, np.random.Generator], Explorer]
"""``(envs, agent, rng) -> Explorer``: the run's explorer, made once its envs and agent are
(the method's builder, given the run's own parts: ``methods.spec.step_method``)."""


class ActorTerms(Protocol):
    """A method's further term of the actor's loss, drawn anew for every update (its own
    batch from the replay buffer, say): None where it has nothing to add yet."""

    def draw(self, rng: np.random.Generator) -> ActorTerm | None: ...


MakeActorTerms = Callable[[HerReplayBuffer], "ActorTerms | None"]
"""``(buffer) -> ActorTerms | None``: the run's further actor terms, if its method adds any."""


class StepTrainer(EpochLoop):
    """DDPG + HER whose rounds the explorer ``make_explorer`` makes acts in, step by step."""

    agent: DDPGAgent
    buffer: HerReplayBuffer

    def __init__(
        self,
        spec: RunSpec,
        ctx: RunContext,
        make_explorer: MakeExplorer,
        make_actor_terms: MakeActorTerms | None = None,
    ) -> None:
        super().__init__(spec, ctx)
        cfg, envs = self.cfg, self.envs
        self.agent = DDPGAgent(envs.obs_dim, envs.goal_dim, envs.action_dim, cfg.network, cfg.ddpg)
        self.buffer = HerReplayBuffer.for_envs(
            max(1, cfg.ddpg.buffer_size // envs.horizon), envs, cfg.her
        )
        self.explorer = make_explorer(envs, self.agent, self.rng)
        self.explorer.clock = self.clock
        self.policy = self.clock.timed("act/policy", self.agent.act)
        self.actor_terms = None if make_actor_terms is None else make_actor_terms(self.buffer)

    def collect_round(self, record: bool) -> tuple[np.ndarray, RolloutRecorder | None]:
        envs, explorer, clock = self.envs, self.explorer, self.clock
        episode = _new_episode_arrays(len(envs), envs.horizon, envs)
        with clock.part("env/reset"):
            obs = envs.reset()
        explorer.start_episodes(np.arange(len(envs)))
        _record(episode, 0, obs)
        recorder = (
            RolloutRecorder.start(lambda: envs.poses(0), obs["desired_goal"][0]) if record else None
        )
        for t in range(envs.horizon):
            with clock.part("act/explore"):
                actions = explorer.act(obs, self.policy, self.progress())
            planned = explorer.take_trees()
            episode["action"][:, t] = actions
            with clock.part("env/step"):
                obs, success, info = envs.step(actions)
            labels = explorer.labels()
            if recorder is not None:
                recorder.trees += [(t, tree) for env, tree in planned if env == 0]
                recorder.step(actions[0], success[0], labels[0])
            _record(episode, t + 1, obs)
            episode["marked"][:, t] = [label != POLICY for label in labels]
            for key, values in info.items():
                episode["info"][key][:, t] = values
            self.step_done()
        with clock.part("store"):
            _store(self.buffer, self.agent, episode, self.rng)
        return success, recorder

    def update_cycle(self) -> list[dict[str, float]]:
        if not self.buffer.size:
            return []
        losses = [
            update(
                self.agent,
                self.buffer,
                self.cfg.ddpg.batch_size,
                self.actor_terms,
                self.rng,
                self.clock,
            )
            for _ in range(self.cfg.updates_per_cycle)
        ]
        with self.clock.part("update/target"):
            self.agent.end_cycle()
        return losses

    def evaluate(self, envs: LockstepGoalEnvs, episodes: int) -> tuple[float, RolloutRecorder]:
        return evaluate(self.agent, envs, episodes)

    def explored(self) -> dict[str, float]:
        return self.explorer.metrics()

    def state_dict(self) -> dict[str, Any]:
        return {"explorer": self.explorer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.explorer.load_state_dict(state["explorer"])


def update(
    agent: DDPGAgent,
    buffer: HerReplayBuffer,
    batch_size: int,
    actor_terms: ActorTerms | None,
    rng: np.random.Generator,
    clock: PartClock,
) -> dict[str, float]:
    """One gradient update on a HER batch (and the method's actor term, if any)."""
    with clock.part("her_sampling"):
        batch = buffer.sample(batch_size, rng)
        term = None if actor_terms is None else actor_terms.draw(rng)
    with clock.part("update/gradient"):
        return agent.update(batch, term)


def evaluate(
    agent: DDPGAgent,
    envs: LockstepGoalEnvs,
    episodes: int,
    seen: list[dict[str, np.ndarray]] | None = None,
    explorer: Explorer | None = None,
    starts: np.ndarray | None = None,
) -> tuple[float, RolloutRecorder]:
    """Success rate of the deterministic policy at the last step of fresh episodes, and the
    record of the first one; ``seen``, where given, gets each episode's observations and
    desired goals ([steps + 1, dim] each) and its success after each step ([steps]). With
    ``explorer`` the episodes act as training does, through it (at the end of training's
    schedules). With ``starts`` (``start_seeds``) episode k starts from the env seeded
    ``starts[k]``: a list of starts that is the same for every policy, whatever the envs."""
    successes: list[np.ndarray] = []
    first: RolloutRecorder | None = None
    for index in range(math.ceil(episodes / len(envs))):
        obs = envs.reset(round_starts(starts, index, len(envs)))
        observed, solved = [obs], []  # kept for ``seen`` alone
        recording = None
        if first is None:
            first = recording = RolloutRecorder.start(lambda: envs.poses(0), obs["desired_goal"][0])
        if explorer is not None:
            explorer.start_episodes(np.arange(len(envs)))
        for _ in range(envs.horizon):
            if explorer is None:
                actions = agent.act(obs["observation"], obs["desired_goal"])
            else:
                actions = explorer.act(obs, agent.act, 1.0)
            obs, success, _ = envs.step(actions)
            if seen is not None:
                observed.append(obs)
                solved.append(success)
            if recording is not None:
                recording.step(actions[0], success[0])
        successes.append(success)
        if seen is not None:
            seen += episodes_seen(observed, solved)
    if seen is not None:
        del seen[episodes:]
    assert first is not None, "at least one episode"
    return float(np.concatenate(successes)[:episodes].mean()), first


def start_seeds(seed: int, episodes: int, n_envs: int) -> np.ndarray:
    """A seeded list of env seeds, one per episode of ``evaluate`` (rounded up to whole
    rounds of ``n_envs``): a named list of starts."""
    rounds = math.ceil(episodes / n_envs)
    return np.random.default_rng(seed).integers(0, 2**31 - 1, rounds * n_envs)


def round_starts(starts: np.ndarray | None, index: int, n_envs: int) -> list[int] | None:
    """The env seeds of round ``index`` of a list of starts (``start_seeds``), one per env;
    None (the envs' own next starts) without one."""
    if starts is None:
        return None
    return [int(seed) for seed in starts[index * n_envs : (index + 1) * n_envs]]


EPISODE_KEYS = ("observation", "desired_goal")


def episodes_seen(
    observed: list[dict[str, np.ndarray]], solved: list[np.ndarray]
) -> list[dict[str, np.ndarray]]:
    """Per env of a lockstep episode: its observations and desired goals [steps + 1, dim] and
    its success after each step [steps]."""
    batch = {key: np.stack([obs[key] for obs in observed], axis=1) for key in EPISODE_KEYS}
    batch["success"] = np.stack(solved, axis=1)
    return [{key: values[env] for key, values in batch.items()} for env in range(len(solved[0]))]


def _new_episode_arrays(n: int, horizon: int, envs: LockstepGoalEnvs) -> dict[str, Any]:
    return {
        "observation": np.zeros((n, horizon + 1, envs.obs_dim), np.float32),
        "achieved_goal": np.zeros((n, horizon + 1, envs.goal_dim), np.float32),
        "desired_goal": np.zeros((n, horizon + 1, envs.goal_dim), np.float32),
        "action": np.zeros((n, horizon, envs.action_dim), np.float32),
        "info": {key: np.zeros((n, horizon), np.float32) for key in envs.info_keys},
        "marked": np.zeros((n, horizon), bool),
    }


def _record(episode: dict[str, Any], t: int, obs: dict[str, np.ndarray]) -> None:
    for key in ("observation", "achieved_goal", "desired_goal"):
        episode[key][:, t] = obs[key]


def _store(
    buffer: HerReplayBuffer,
    agent: DDPGAgent,
    episode: dict[str, Any],
    rng: np.random.Generator,
) -> None:
    """Add finished episodes to the buffer and update the normalisers with relabelled samples
    of them (as the HER baselines do, so goal statistics cover the relabelled goals)."""
    obs, achieved = episode["observation"], episode["achieved_goal"]
    goal, action = episode["desired_goal"][:, :-1], episode["action"]
    buffer.add_episodes(obs, achieved, goal, action, episode["info"], episode["marked"])
    episodes = np.repeat(np.arange(len(obs)), buffer.horizon)
    samples = buffer.relabel(obs, achieved, goal, action, episode["info"], episodes, rng)
    agent.obs_norm.update(samples.obs)
    agent.goal_norm.update(samples.goal)


__all__ = ["MakeExplorer", "StepTrainer", "evaluate", "start_seeds"]

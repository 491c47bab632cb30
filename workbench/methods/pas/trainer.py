"""PAS and HER-PAS: DDPG over the skills as parameterized macro-actions.

PAS (Hausknecht and Stone, 2016) learns a meta-controller whose action is a choice of skill and
three parameters per skill in [-1, 1]; the chosen skill runs to termination (sub-goal reached,
its step limit, the task's goal reached, or the episode's end; or a fixed number of steps,
``commit``) towards the sub-goal its parameters place in its goal space. A macro transition's
reward is the sum of the low-level rewards over its k steps (as the authors' code sums them),
and its target bootstraps with gamma^k. The parameters are bounded by inverting gradients (a
gradient that pushes an output towards a bound is scaled by its distance to that bound, PAS's
rule) in place of a tanh.

The choice is, by default, the authors' code's: logits per skill, the skill sampled from their
softmax with the Gumbel trick, and the critic shown the chosen skill's one-hot (gradients
straight through). ``choice='scores'`` is PAS's: one bounded score per skill, the best one runs,
the critic shown the scores. The critic sees the chosen skill's parameters only, the others
zeroed (``critic_params='all'``: every skill's).

HER-PAS adds hindsight at the macro level: every macro transition of an episode that failed is
stored a second time with the goal the episode reached (g' = s_T), each of its low-level steps
re-rewarded under g' (``hindsight='future'``: every transition, with a goal reached at the end
of itself or of a later one).

Budget and evaluation are those of the other methods: an epoch is ``episodes_per_epoch``
episodes of ``horizon`` low-level steps, with updates after every ``steps / cycles`` low-level
steps, as many per macro transition as the other methods make per low-level step
(``updates_per_cycle`` per cycle's steps); the deterministic meta-controller is tested on
``eval_episodes`` fresh episodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from workbench.methods.pas.config import MacroConfig
from workbench.rl.ddpg import DDPGAgent, Transitions
from workbench.rl.epoch_loop import EpochLoop, RunContext, TrainedRun
from workbench.rl.policy_file import agent_from_payload
from workbench.rl.rollouts import RolloutRecorder
from workbench.rl.trainer import episodes_seen, round_starts
from workbench.rl.vec_env import LockstepGoalEnvs

if TYPE_CHECKING:
    from workbench.methods.spec import MethodRun
    from workbench.skills.skill import Skill

PARAMS_PER_SKILL = 3
MACRO_METHODS = ("pas", "her_pas")


def invert_gradients(actions: torch.Tensor) -> torch.Tensor:
    """``actions`` whose gradient is scaled towards the bounds [-1, 1] (PAS): an increase is
    scaled by (1 - a) / 2, a decrease by (a + 1) / 2."""

    def scale(grad: torch.Tensor) -> torch.Tensor:
        # the actor's loss is -Q: a negative gradient increases the action
        up = (1.0 - actions.detach()) / 2.0
        down = (actions.detach() + 1.0) / 2.0
        return torch.where(grad < 0, grad * up, grad * down)

    actions.register_hook(scale)
    return actions


class MacroAgent(DDPGAgent):
    """DDPG over the parameterized action: the actor's outputs are the choice part (a score or
    logit per skill) and each skill's parameters, bounded by inverting gradients; the critic is
    shown the choice (scores, or the chosen skill's one-hot) and the parameters."""

    compiles_update = False
    """The skill sampled by the Gumbel trick and the inverted gradients' hooks stay eager:
    ``train.ddpg.compile`` (the DDPG + HER methods' speed-up) leaves this update alone."""

    def __init__(self, *agent_args: Any, macro: MacroConfig, **agent_kwargs: Any) -> None:
        """``DDPGAgent``'s arguments, its action size n_skills x (1 + PARAMS_PER_SKILL)."""
        super().__init__(*agent_args, **agent_kwargs)
        self.macro = macro
        self.n_skills = self.actor.head.out_features // (1 + PARAMS_PER_SKILL)

    def critic_view(self, choice: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        """The action as the critic sees it; ``choice`` the scores or one-hot, ``params`` all
        skills' parameters."""
        if self.macro.critic_params == "chosen":
            if self.macro.choice == "gumbel_softmax":
                mask = choice  # straight-through: the one-hot forward, softmax gradients back
            else:
                mask = torch.nn.functional.one_hot(choice.detach().argmax(1), self.n_skills)
            params = (params.view(len(params), self.n_skills, -1) * mask[..., None]).flatten(1)
        return torch.cat([choice, params], dim=1)

    def greedy(self, raw: torch.Tensor) -> torch.Tensor:
        """The deterministic action (critic view) of the actor's raw outputs."""
        choice, params = raw[:, : self.n_skills], raw[:, self.n_skills :].clamp(-1, 1)
        if self.macro.choice == "gumbel_softmax":
            choice = torch.nn.functional.one_hot(choice.argmax(1), self.n_skills).float()
        else:
            choice = choice.clamp(-1, 1)
        return self.critic_view(choice, params)

    def policy_actions(self, inputs: torch.Tensor) -> torch.Tensor:
        """Differentiable actions for the actor's loss: bounded outputs have their gradient
        inverted at the bounds; a Gumbel-softmax choice is sampled, hard, straight through."""
        raw = self.actor.pre_activation(inputs)
        choice, params = raw[:, : self.n_skills], invert_gradients(raw[:, self.n_skills :])
        if self.macro.choice == "gumbel_softmax":
            choice = torch.nn.functional.gumbel_softmax(
                choice, tau=self.macro.temperature, hard=True
            )
        else:
            choice = invert_gradients(choice)
        return self.critic_view(choice, params)

    def target_actions(self, next_inputs: torch.Tensor) -> torch.Tensor:
        return self.greedy(self.actor_target.pre_activation(next_inputs))

    def discounts(self, batch: Transitions) -> torch.Tensor:
        """gamma^k of each macro transition of k low-level steps."""
        assert isinstance(batch, MacroBuffer), "a macro agent learns from macro transitions"
        return torch.as_tensor(batch.discount)

    def penalised_policy_actions(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        actions = self.policy_actions(inputs)  # unpenalised (action_penalty): no pre-activation
        return actions, actions

    def action_penalty(self, actions: torch.Tensor) -> float:
        return 0.0  # the parameters are bounded by inverting gradients, not penalised

    @torch.inference_mode()
    def act(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return self.greedy(self.actor.pre_activation(self.inputs(obs, goal))).numpy()

    @torch.inference_mode()
    def explore(
        self,
        obs: np.ndarray,
        goal: np.ndarray,
        noise_std: float,
        random_eps: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """A noisy action (critic view): Gaussian noise on scores and parameters, or a
        Gumbel-sampled skill; with probability ``random_eps`` a uniformly random one."""
        raw = self.actor.pre_activation(self.inputs(obs, goal)).numpy()
        n, k = raw.shape[0], self.n_skills
        noisy = np.clip(raw + noise_std * rng.standard_normal(raw.shape), -1, 1)
        if self.macro.choice == "gumbel_softmax":
            noisy[:, :k] = np.eye(k)[(raw[:, :k] + rng.gumbel(size=(n, k))).argmax(1)]
        random = np.asarray(rng.random(n) < random_eps)
        if random.any():
            uniform = rng.uniform(-1, 1, (int(random.sum()), raw.shape[1]))
            if self.macro.choice == "gumbel_softmax":
                uniform[:, :k] = np.eye(k)[rng.integers(0, k, len(uniform))]
            noisy[random] = uniform
        tensor = torch.as_tensor(noisy, dtype=torch.float32)
        return self.critic_view(tensor[:, :k], tensor[:, k:]).numpy()


@dataclass
class MacroBuffer:
    """Macro transitions (s, g, a, R, gamma^k, s'), oldest overwritten when full; a sampled
    batch is one too."""

    obs: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    discount: np.ndarray
    next_obs: np.ndarray
    size: int = 0
    next_slot: int = 0

    @classmethod
    def empty(cls, capacity: int, obs_dim: int, goal_dim: int, action_dim: int) -> MacroBuffer:
        def zeros(*shape: int) -> np.ndarray:
            return np.zeros((capacity, *shape), np.float32)

        return cls(
            zeros(obs_dim), zeros(goal_dim), zeros(action_dim), zeros(), zeros(), zeros(obs_dim)
        )

    def add(self, **columns: np.ndarray) -> None:
        n = len(columns["obs"])
        slots = (self.next_slot + np.arange(n)) % len(self.obs)
        for key, values in columns.items():
            getattr(self, key)[slots] = values
        self.next_slot = int(slots[-1] + 1) % len(self.obs) if n else self.next_slot
        self.size = min(self.size + n, len(self.obs))

    def sample(self, n: int, rng: np.random.Generator) -> MacroBuffer:
        rows = rng.integers(0, self.size, n)
        return MacroBuffer(**{key: getattr(self, key)[rows] for key in MACRO_FIELDS}, size=n)

    def state_dict(self) -> dict[str, object]:
        n = self.size
        arrays = {k: torch.from_numpy(getattr(self, k)[:n].copy()) for k in MACRO_FIELDS}
        return {**arrays, "next_slot": self.next_slot}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = len(state["obs"])
        for key in MACRO_FIELDS:
            getattr(self, key)[:n] = state[key].numpy()
        self.size, self.next_slot = n, int(state["next_slot"])


MACRO_FIELDS = ("obs", "goal", "action", "reward", "discount", "next_obs")


def choose(action: np.ndarray, n_skills: int) -> tuple[np.ndarray, np.ndarray]:
    """Skill indices (the best score, or the one-hot's) and their parameters mapped to [0, 1]^3."""
    skill = action[:, :n_skills].argmax(axis=1)
    params = action[:, n_skills:].reshape(len(action), n_skills, PARAMS_PER_SKILL)
    unit = (params[np.arange(len(action)), skill] + 1.0) / 2.0
    return skill, unit


@dataclass
class MacroTransition:
    """One macro-action in one env: where it began, the action, and per low-level step its
    reward, achieved goal and reward info (for hindsight); ``next_obs`` where it ended."""

    env: int
    obs: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    rewards: list[float] = field(default_factory=list)
    achieved: list[np.ndarray] = field(default_factory=list)
    info: list[dict[str, Any]] = field(default_factory=list)
    next_obs: np.ndarray | None = None


@dataclass
class MacroEpisode:
    """A lockstep episode of macro-actions: its transitions in order, each env's success and
    achieved goal at the end, and env 0's record if one was asked for."""

    transitions: list[MacroTransition]
    success: np.ndarray
    final_achieved: np.ndarray
    record: RolloutRecorder | None


@dataclass
class _Call:
    """A skill running in an env: its transition, skill index, sub-goal, steps so far."""

    transition: MacroTransition
    skill: int
    subgoal: np.ndarray
    steps: int = 0


def run_macro_episode(
    envs: LockstepGoalEnvs,
    skills: list[Skill],
    act: Callable[[np.ndarray, np.ndarray], np.ndarray],
    on_step: Callable[[], None] | None = None,
    commit: int | None = None,
    record: bool = False,
    starts: list[int] | None = None,
    seen: list[dict[str, np.ndarray]] | None = None,
) -> MacroEpisode:
    """One episode in every env, macro-action by macro-action. ``act(obs, goal)`` gives the
    parameterized actions; ``on_step()`` is called after every low-level step; a skill runs
    until it terminates, or ``commit`` steps if given. With ``record``, env 0's steps are
    recorded, each labelled with the skill that took it. ``starts``: the envs' seeds
    (``round_starts``); ``seen`` gets each env's low-level episode as ``evaluate``'s does."""
    n, horizon = len(envs), envs.horizon
    obs = envs.reset(starts)
    observed, solved = [obs], []  # kept for ``seen`` alone
    recorder = (
        RolloutRecorder.start(lambda: envs.poses(0), obs["desired_goal"][0]) if record else None
    )
    transitions: list[MacroTransition] = []
    running: list[_Call | None] = [None] * n
    success = np.zeros(n)
    for t in range(1, horizon + 1):
        for env in range(n):
            if running[env] is None:
                state = obs["observation"][env : env + 1]
                action = act(state, obs["desired_goal"][env : env + 1])[0]
                skill, unit = choose(action[None], len(skills))
                subgoal = skills[skill[0]].spec.goals_from_unit(
                    torch.as_tensor(state, dtype=torch.float32),
                    torch.as_tensor(unit, dtype=torch.float32),
                )[0]
                transition = MacroTransition(
                    env, state[0].copy(), obs["desired_goal"][env].copy(), action
                )
                transitions.append(transition)
                running[env] = _Call(transition, int(skill[0]), subgoal.numpy())
        calls = [call for call in running if call is not None]
        assert len(calls) == n, "every env runs a skill at every step"
        actions = np.stack(
            [
                skills[call.skill].act(obs["observation"][e : e + 1], call.subgoal[None])[0]
                for e, call in enumerate(calls)
            ]
        )
        obs, success, info = envs.step(actions)
        if seen is not None:
            observed.append(obs)
            solved.append(success)
        if recorder is not None:
            recorder.step(actions[0], success[0], skills[calls[0].skill].name)
        if on_step is not None:
            on_step()
        rewards = envs.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        for env, call in enumerate(calls):
            transition = call.transition
            transition.rewards.append(float(rewards[env]))
            transition.achieved.append(obs["achieved_goal"][env].copy())
            transition.info.append({k: v[env] for k, v in info.items()})
            call.steps += 1
            if commit is None:
                done = bool(
                    skills[call.skill].terminated(
                        obs["observation"][env], call.subgoal, np.asarray(call.steps), success[env]
                    )
                )
            else:
                done = call.steps >= commit
            if done or t == horizon:
                transition.next_obs = obs["observation"][env].copy()
                running[env] = None
    if seen is not None:
        seen += episodes_seen(observed, solved)
    return MacroEpisode(transitions, success, obs["achieved_goal"].copy(), recorder)


RewardFunction = Callable[[np.ndarray, np.ndarray, dict[str, np.ndarray]], np.ndarray]


def macro_columns(
    transitions: list[MacroTransition],
    gamma: float,
    goals: np.ndarray | None = None,
    reward_fn: RewardFunction | None = None,
    done_on_success: bool = False,
) -> dict[str, np.ndarray]:
    """Buffer columns of transitions; with ``goals`` (one per transition), relabelled: each
    low-level step re-rewarded by ``reward_fn`` under the transition's new goal. With
    ``done_on_success`` a transition whose last step reaches its goal is discounted to 0."""
    rewards, discounts = [], []
    for index, transition in enumerate(transitions):
        step_rewards = np.asarray(transition.rewards)
        if goals is not None:
            assert reward_fn is not None, "relabelled goals are rescored by the env's reward"
            achieved = np.stack(transition.achieved)
            info = {
                k: np.array([step[k] for step in transition.info])
                for k in (transition.info[0] or {})
            }
            step_rewards = reward_fn(
                achieved, np.repeat(goals[index][None], len(achieved), 0), info
            )
        rewards.append(float(np.sum(step_rewards)))
        done = done_on_success and step_rewards[-1] == 0
        discounts.append(0.0 if done else gamma ** len(step_rewards))
    return {
        "obs": np.stack([t.obs for t in transitions]),
        "goal": np.stack([t.goal for t in transitions]) if goals is None else goals,
        "action": np.stack([t.action for t in transitions]),
        "reward": np.asarray(rewards, np.float32),
        "discount": np.asarray(discounts, np.float32),
        "next_obs": np.stack([t.next_obs for t in transitions if t.next_obs is not None]),
    }


def hindsight_goals(
    episode: MacroEpisode, strategy: str, rng: np.random.Generator
) -> tuple[list[MacroTransition], list[np.ndarray]]:
    """The macro transitions HER-PAS stores again and their new goals: with ``final``, those
    of failed episodes, with the goal their episode reached; with ``future``, all, each with the
    goal achieved at the end of itself or of a later transition of its episode."""
    transitions = episode.transitions
    if strategy == "final":
        failed = [t for t in transitions if episode.success[t.env] < 0.5]
        return failed, [episode.final_achieved[t.env] for t in failed]
    goals = []
    for index, transition in enumerate(transitions):
        later = [t for t in transitions[index:] if t.env == transition.env]
        goals.append(later[rng.integers(len(later))].achieved[-1])
    return transitions, goals


class MacroTrainer(EpochLoop):
    """PAS, or with ``hindsight`` HER-PAS (each episode's macro transitions also relabelled
    with goals it reached): rounds of macro episodes, the meta-controller's updates at the
    cycles' ends as the replay ratio owes them."""

    agent: MacroAgent
    buffer: MacroBuffer

    def __init__(
        self,
        run: MethodRun,
        ctx: RunContext,
        hindsight: bool = False,
    ) -> None:
        super().__init__(run.spec, ctx)
        self.hindsight = hindsight
        cfg, envs = self.cfg, self.envs
        library, skill_set = run.skill_library()
        self.macro = run.section(MacroConfig)
        self.skills, _ = library.select(skill_set)
        action_dim = len(self.skills) * (1 + PARAMS_PER_SKILL)
        self.agent = MacroAgent(
            envs.obs_dim, envs.goal_dim, action_dim, cfg.network, cfg.ddpg, macro=self.macro
        )
        self.buffer = MacroBuffer.empty(
            cfg.ddpg.buffer_size // 10, envs.obs_dim, envs.goal_dim, action_dim
        )
        # the replay ratio of the other methods (updates per transition collected), applied to
        # macro transitions: a macro decision earns updates_per_cycle / (steps per cycle) updates
        self.updates_per_decision = cfg.updates_per_cycle * cfg.cycles / self.epoch_steps
        self.owed_updates = 0.0
        self.macro_steps = 0

    def explore(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        self.owed_updates += self.updates_per_decision
        noise = self.cfg.noise
        return self.agent.explore(obs, goal, noise.noise_std, noise.random_eps, self.rng)

    def collect_round(self, record: bool) -> tuple[np.ndarray, RolloutRecorder | None]:
        agent, envs = self.agent, self.envs
        gamma, done_on_success = self.cfg.ddpg.gamma, self.cfg.ddpg.done_on_success
        episode = run_macro_episode(
            envs, self.skills, self.explore, self.step_done, self.macro.commit, record
        )
        transitions = episode.transitions
        self.macro_steps += len(transitions)
        columns = macro_columns(transitions, gamma, done_on_success=done_on_success)
        self.buffer.add(**columns)
        agent.obs_norm.update(columns["obs"])
        agent.goal_norm.update(columns["goal"])
        if self.hindsight:
            chosen, goals = hindsight_goals(episode, self.macro.hindsight, self.rng)
            if chosen:
                new_goals = np.stack(goals)
                relabelled = macro_columns(
                    chosen, gamma, new_goals, envs.compute_reward, done_on_success
                )
                self.buffer.add(**relabelled)
                agent.goal_norm.update(new_goals)
        return episode.success, episode.record

    def update_cycle(self) -> list[dict[str, float]]:
        if not self.buffer.size or self.owed_updates < 1:
            return []
        updates = int(self.owed_updates)
        self.owed_updates -= updates
        batch_size = self.cfg.ddpg.batch_size
        losses = [
            self.agent.update(self.buffer.sample(batch_size, self.rng)) for _ in range(updates)
        ]
        self.agent.end_cycle()
        return losses

    def evaluate(self, envs: LockstepGoalEnvs, episodes: int) -> tuple[float, RolloutRecorder]:
        return evaluate_pas(self.agent, self.skills, envs, episodes, self.macro.commit)

    def explored(self) -> dict[str, float]:
        per_episode = self.macro_steps / (self.rounds * len(self.envs))
        self.macro_steps = 0
        return {"explore/macro_steps_per_episode": per_episode}

    def state_dict(self) -> dict[str, Any]:
        return {"owed_updates": self.owed_updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.owed_updates = float(state["owed_updates"])


def train_pas(run: MethodRun, ctx: RunContext) -> TrainedRun:
    """Train PAS on one task."""
    return MacroTrainer(run, ctx).learn()


def train_her_pas(run: MethodRun, ctx: RunContext) -> TrainedRun:
    """Train HER-PAS on one task: PAS with its macro transitions relabelled in hindsight."""
    return MacroTrainer(run, ctx, hindsight=True).learn()


def evaluate_pas(
    agent: MacroAgent,
    skills: list[Skill],
    envs: LockstepGoalEnvs,
    episodes: int,
    commit: int | None = None,
    seen: list[dict[str, np.ndarray]] | None = None,
    starts: np.ndarray | None = None,
) -> tuple[float, RolloutRecorder]:
    """Success of the deterministic meta-controller at the last step of fresh episodes, and the
    record of the first; ``seen`` and ``starts`` as the primitive policies' ``evaluate``
    takes them (the same seeded starts, each episode's steps for its phases)."""
    played = [
        run_macro_episode(
            envs,
            skills,
            agent.act,
            commit=commit,
            record=index == 0,
            starts=round_starts(starts, index, len(envs)),
            seen=seen,
        )
        for index in range(math.ceil(episodes / len(envs)))
    ]
    if seen is not None:
        del seen[episodes:]
    success = np.concatenate([episode.success for episode in played])[:episodes]
    record = played[0].record
    assert record is not None, "the first episode is recorded"
    return float(success.mean()), record


def evaluate_macro_policy(
    run: MethodRun,
    payload: dict[str, Any],
    envs: LockstepGoalEnvs,
    episodes: int,
    seen: list[dict[str, np.ndarray]] | None = None,
    starts: np.ndarray | None = None,
) -> tuple[MacroAgent, float]:
    """A PAS policy file's meta-controller and its success (``MethodSpec.evaluate``), played
    through the run's skill set of its library."""
    library, skill_set = run.skill_library()
    macro = run.section(MacroConfig)
    skills, _ = library.select(skill_set)
    agent = agent_from_payload(payload, MacroAgent, macro=macro)
    assert isinstance(agent, MacroAgent)
    return agent, evaluate_pas(agent, skills, envs, episodes, macro.commit, seen, starts)[0]

"""Several goal envs stepped in lockstep through fixed-length episodes.

HER stores whole episodes, so all envs start and end their episodes together; that keeps the
rollout arrays rectangular and the epoch boundaries on episode boundaries (which makes a resumed
run continue exactly as an uninterrupted one).

The envs step one after another in this process (``stepping="serial"``), each on a thread of
its own (``"threads"``: MuJoCo releases the GIL inside ``mj_step``, so their physics runs in
parallel with no pipe in between), or each in a process of its own (``"processes"``). Each env
is seeded the same way in all three and nothing else differs, so they give the same episodes
bit for bit.
"""

from __future__ import annotations

import math
import multiprocessing
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from workbench.envs.registry import make_env
from workbench.envs.video import EpisodeVideos, episode_video
from workbench.rl.config import EnvStepping

StepResult = tuple[dict[str, np.ndarray], float, dict[str, Any]]


def video_prefix(seed: int) -> str:
    """The MP4 names of the env made with ``seed`` begin with this."""
    return f"seed{seed}-"


def surplus_videos(folder: Path, seed: int, n_envs: int, episodes: int) -> list[Path]:
    """The videos of episodes that lockstep envs seeded ``seed``, ``seed + 1``, ... play beyond
    the first ``episodes`` (whole rounds of ``n_envs`` are played, the first ``episodes``
    counted): the last round's envs past the count."""
    rounds = math.ceil(episodes / n_envs)
    counted = episodes - (rounds - 1) * n_envs
    return [
        episode_video(folder, video_prefix(seed + index), rounds - 1)
        for index in range(counted, n_envs)
    ]


@dataclass(frozen=True)
class EnvRecipe:
    """How each env of a vector is made (picklable, for env processes): the id, its variant,
    the keyword arguments of ``gym.make``, and a folder for one MP4 per episode, if any."""

    env_id: str
    variant: str
    kwargs: dict[str, Any]
    video: str | None = None

    def make(self, seed: int) -> gym.Env:
        if self.video is None:
            env = make_env(self.env_id, variant=self.variant, **self.kwargs)
        else:
            rendered = make_env(
                self.env_id, variant=self.variant, render_mode="rgb_array", **self.kwargs
            )
            env = EpisodeVideos(rendered, Path(self.video), prefix=video_prefix(seed))
        env.reset(seed=seed)  # creates the env's generator from the run's seed
        env.action_space.seed(seed)
        return env


def _reward_info_keys(env: gym.Env) -> tuple[str, ...]:
    return tuple(getattr(env.unwrapped, "reward_info_keys", ()))


def _step(env: gym.Env, action: np.ndarray) -> StepResult:
    """The observation, ``is_success`` and the info values ``compute_reward`` needs (only
    those cross a pipe)."""
    obs, _, _, _, info = env.step(action)
    return obs, float(info.get("is_success", 0.0)), {k: info[k] for k in _reward_info_keys(env)}


def _poses(env: gym.Env) -> np.ndarray | None:
    poses = getattr(env.unwrapped, "poses", None)
    return None if poses is None else poses()


def _physics_seconds(env: gym.Env) -> float:
    """Seconds the env spent in its physics so far (0 for an env that does not count them)."""
    seconds = getattr(env.unwrapped, "physics_seconds", None)
    return 0.0 if seconds is None else seconds()


def _rng_state(env: gym.Env) -> dict:
    return dict(env.unwrapped.np_random.bit_generator.state)


def _set_rng_state(env: gym.Env, state: dict) -> None:
    env.unwrapped.np_random.bit_generator.state = state


COMMANDS = {
    "reset": lambda env, seed: env.reset(seed=seed)[0],
    "step": _step,
    "poses": lambda env, _: _poses(env),
    "physics_seconds": lambda env, _: _physics_seconds(env),
    "rng_state": lambda env, _: _rng_state(env),
    "set_rng_state": _set_rng_state,
}


def _serve(connection: Any, recipe: EnvRecipe, seed: int) -> None:
    """An env's process: runs the commands that arrive until told to close, or until the
    trainer's end of the pipe closes (the trainer died)."""
    env = recipe.make(seed)
    try:
        while True:
            command, argument = connection.recv()
            if command == "close":
                return
            connection.send(COMMANDS[command](env, argument))
    except EOFError:
        return
    finally:
        env.close()


class _EnvHandle(Protocol):
    """One env of the lockstep, wherever it steps."""

    def send(self, command: str, argument: Any = None) -> None: ...

    def receive(self) -> Any: ...

    def close(self) -> None: ...


class _LocalEnv:
    """An env in this process; ``send`` runs the command, ``receive`` returns its result."""

    def __init__(self, recipe: EnvRecipe, seed: int) -> None:
        self.env = recipe.make(seed)
        self._result: Any = None

    def send(self, command: str, argument: Any = None) -> None:
        self._result = COMMANDS[command](self.env, argument)

    def receive(self) -> Any:
        return self._result

    def close(self) -> None:
        self.env.close()


class _ThreadEnv:
    """An env in this process whose commands run on a thread of its own (the env is made
    there too, so a renderer's context belongs to that thread); ``send`` returns at once,
    ``receive`` waits."""

    def __init__(self, recipe: EnvRecipe, seed: int) -> None:
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"env{seed}")
        self.env = self._thread.submit(recipe.make, seed).result()
        self._result: Future | None = None

    def send(self, command: str, argument: Any = None) -> None:
        self._result = self._thread.submit(COMMANDS[command], self.env, argument)

    def receive(self) -> Any:
        assert self._result is not None, "receive before send"
        return self._result.result()

    def close(self) -> None:
        self._thread.submit(self.env.close).result()
        self._thread.shutdown()


class _RemoteEnv:
    """An env in a process of its own; ``send`` returns at once, ``receive`` waits."""

    def __init__(self, recipe: EnvRecipe, seed: int) -> None:
        context = multiprocessing.get_context("spawn")
        self.connection, remote = context.Pipe()
        self.process = context.Process(target=_serve, args=(remote, recipe, seed), daemon=True)
        self.process.start()
        remote.close()

    def send(self, command: str, argument: Any = None) -> None:
        self.connection.send((command, argument))

    def receive(self) -> Any:
        try:
            return self.connection.recv()
        except (EOFError, ConnectionError):
            self.process.join(timeout=5)
            raise RuntimeError(
                f"the process of an env died (exit code {self.process.exitcode})"
            ) from None

    def close(self) -> None:
        if self.process.is_alive():
            self.connection.send(("close", None))
            self.process.join(timeout=10)
        self.connection.close()


class LockstepGoalEnvs:
    def __init__(
        self,
        env_id: str,
        n_envs: int,
        seed: int,
        horizon: int | None = None,
        variant: str = "train",
        env_kwargs: dict[str, object] | None = None,
        stepping: EnvStepping = "serial",
        video: Path | None = None,
    ) -> None:
        """``video``: a folder that receives an MP4 of every episode of every env."""
        kwargs = {**(env_kwargs or {}), **({"max_episode_steps": horizon} if horizon else {})}
        recipe = EnvRecipe(env_id, variant, kwargs, None if video is None else str(video))
        self.processes = stepping == "processes"
        self.handles: list[_EnvHandle]
        # answers compute_reward and describes the spaces: the first env when it is in this
        # process, else a copy that never steps
        if self.processes:
            self.handles = [_RemoteEnv(recipe, seed + i) for i in range(n_envs)]
            self.reference = make_env(env_id, variant=variant, **kwargs)
        else:
            local: type[_LocalEnv | _ThreadEnv] = _ThreadEnv if stepping == "threads" else _LocalEnv
            in_process = [local(recipe, seed + i) for i in range(n_envs)]
            self.handles, self.reference = list(in_process), in_process[0].env
        self.info_keys = _reward_info_keys(self.reference)
        spec, space = self.reference.spec, self.reference.observation_space
        assert isinstance(space, gym.spaces.Dict), "a goal env"
        limit = spec.max_episode_steps if spec is not None else None
        self.horizon = int(horizon or limit or 0)
        assert self.horizon > 0, f"{env_id} has no time limit: give the episode length"
        self.obs_dim = _width(space["observation"])
        self.goal_dim = _width(space["desired_goal"])
        self.action_dim = _width(self.reference.action_space)

    def __len__(self) -> int:
        return len(self.handles)

    def _all(self, command: str, arguments: list[Any] | None = None) -> list[Any]:
        """Each env's result of ``command``: sent to every env before any result is awaited,
        so that envs on threads or in processes of their own work in parallel."""
        for index, handle in enumerate(self.handles):
            handle.send(command, None if arguments is None else arguments[index])
        return [handle.receive() for handle in self.handles]

    def reset(self, seeds: list[int] | None = None) -> dict[str, np.ndarray]:
        """New episodes in every env; with ``seeds`` (one per env) each env's generator is
        seeded anew first, so that its start is a function of its seed alone."""
        return _stack(self._all("reset", seeds))

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, np.ndarray]]:
        """Observations, the envs' ``is_success`` flags and the reward-info values after one
        step of each env."""
        observations, successes, infos = zip(*self._all("step", list(actions)), strict=True)
        reward_info = {k: np.array([i[k] for i in infos], np.float32) for k in self.info_keys}
        return _stack(list(observations)), np.array(successes), reward_info

    def poses(self, index: int) -> np.ndarray | None:
        """Body poses of env ``index`` for replay (None for envs without them)."""
        self.handles[index].send("poses")
        return self.handles[index].receive()

    def physics_seconds(self) -> float:
        """Seconds all envs spent in their physics so far, summed over the envs (on threads
        or in processes of their own those seconds overlap the learner's)."""
        return float(sum(self._all("physics_seconds")))

    def compute_reward(
        self, achieved: np.ndarray, goal: np.ndarray, info: dict[str, np.ndarray]
    ) -> np.ndarray:
        goal_env: Any = self.reference.unwrapped  # a goal env: compute_reward is its own
        return goal_env.compute_reward(achieved, goal, info)

    def rng_states(self) -> list[dict]:
        return self._all("rng_state")

    def set_rng_states(self, states: list[dict]) -> None:
        self._all("set_rng_state", states)

    def close(self) -> None:
        for handle in self.handles:
            handle.close()
        if self.processes:
            self.reference.close()


def _width(space: gym.Space) -> int:
    assert space.shape is not None, "a box space"
    return space.shape[0]


def _stack(observations: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {
        key: np.stack([obs[key] for obs in observations]).astype(np.float32)
        for key in observations[0]
    }

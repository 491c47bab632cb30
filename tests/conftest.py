from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from workbench import tracking
from workbench.cli import main
from workbench.envs import make_env
from workbench.home import Home
from workbench.models.skill_model import SkillModel, SkillModelConfig
from workbench.rl.config import DDPGConfig, NetworkConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.skills.library import SKILLS
from workbench.skills.loaded import SkillLibrary
from workbench.skills.skill import Skill

# the skill library's stages at a budget of seconds (dotted overrides of a profile's skills)
TINY_LIBRARY = [
    "skills.epochs.transit=1",
    "skills.epochs.grasp=1",
    "skills.epochs.transfer=1",
    "skills.train.episodes_per_epoch=2",
    "skills.train.cycles=2",
    "skills.train.updates_per_cycle=2",
    "skills.train.eval_episodes=2",
    "skills.final_eval_episodes=2",
    "skills.collect.records=6",
    "skills.collect.n_envs=3",
    "skills.models.successor_hidden=[16]",
    "skills.models.success_hidden=[8]",
    "skills.models.max_epochs=2",
]


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    """Exit status, stdout and stderr of ``workbench ARGS``."""
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    captured = capsys.readouterr()
    return exit_info.value.code, captured.out, captured.err


@pytest.fixture
def home(tmp_path) -> Home:
    return Home.resolve(tmp_path / "home")


def read_trace(path) -> list[str]:
    try:
        return path.read_text().splitlines()
    except FileNotFoundError:
        return []


@pytest.fixture(scope="session")
def mlflow_schema(tmp_path_factory) -> Path:
    """A new home's MLflow database, its schema made once per test process: MLflow's own
    migrations take seconds for every new database, and most tests open a new home."""
    database = tmp_path_factory.mktemp("mlflow-schema") / "mlflow.db"
    tracking.initialise_store(f"sqlite:///{database}")
    return database


@pytest.fixture(autouse=True)
def new_stores_from_one_schema(mlflow_schema, monkeypatch):
    """In this process, a home's new sqlite store starts as a copy of ``mlflow_schema``; the
    rest of ``initialise_store`` (the lock, the schema check, a moved home's locations) runs
    as always. Processes the tests start make their stores themselves."""
    initialise = tracking.initialise_store

    def from_schema(tracking_uri: str) -> None:
        database = tracking.sqlite_database(tracking_uri)
        if database is not None and not database.exists():
            database.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(mlflow_schema, database)
        initialise(tracking_uri)

    monkeypatch.setattr(tracking, "initialise_store", from_schema)


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread per test process, as the trainer runs (and faster on 2 cores)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def untrained_skill(name: str, seed: int = 0) -> Skill:
    """A skill with fresh (untrained) networks."""
    spec = SKILLS[name]
    torch.manual_seed(seed)
    action_dim = 4 if spec.controls_gripper else 3
    agent = DDPGAgent(len(spec.state_indices), 3, action_dim, NetworkConfig(), DDPGConfig())
    return Skill(spec, agent)


def task_env(env_id: str = "workbench/PickAndMove-v0", seed: int = 0):
    env = make_env(env_id).unwrapped
    env.reset(seed=seed)
    return env


NAMES = ("transit", "grasp", "transfer")


class ScriptedModel(SkillModel):
    """T moves the object to the sub-goal; u is 1 where sub-goal x > 1.3 (else 0), or 1. Counts
    the calls of u and of T and the rows each was given."""

    def __init__(self, accept_all: bool) -> None:
        super().__init__(25, 3, SkillModelConfig(successor_hidden=[4], success_hidden=[4]))
        self.calls: list[int] = []  # rows per call of u
        self.successor_calls: list[int] = []  # rows per call of T
        self.accept_x = -np.inf if accept_all else 1.3

    def success_probability(self, states, subgoals):
        self.calls.append(len(states))
        return (subgoals[:, 0] > self.accept_x).float()

    def final_states(self, states, subgoals):
        self.successor_calls.append(len(states))
        finals = states.clone()
        finals[:, 3:6] = subgoals
        return finals


def tiny_library() -> SkillLibrary:
    """Untrained skills whose models accept every sub-goal: a library to plan with at once."""
    return SkillLibrary(
        {name: untrained_skill(name) for name in NAMES},
        {name: ScriptedModel(accept_all=True) for name in NAMES},
    )


def synthetic_records(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Skill outcomes of a known rule: T moves the object halfway to the sub-goal, u is a
    half-space of sub-goal and object position."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1, 1, (n, 25)).astype(np.float32)
    subgoal = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    final = start.copy()
    final[:, 3:6] = 0.5 * start[:, 3:6] + 0.5 * subgoal  # the object goes halfway to the goal
    final[:, 0:3] = subgoal
    success = (subgoal[:, 0] + start[:, 3] > 0).astype(np.float32)
    return {"start": start, "subgoal": subgoal, "final": final, "success": success}

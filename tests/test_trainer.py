"""The DDPG + HER learner: it learns, HER matters, and its checkpoints restore it exactly (a
SIGKILLed task run of every method resuming exactly: tests/test_random_kills.py)."""

from __future__ import annotations

from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from workbench.methods import train
from workbench.methods.her.explorer import ActionNoiseExplorer, explorer_for_run
from workbench.rl.callbacks import Callback
from workbench.rl.config import NoiseConfig, TrainConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.trainer import StepTrainer
from workbench.run_config import TaskRunConfig


def reach_run(strategy: str, epochs: int, seed: int = 0) -> TaskRunConfig:
    train_config = TrainConfig(epochs=epochs, eval_episodes=20)
    train_config.her.strategy = strategy
    return TaskRunConfig(env="FetchReach-v4", seed=seed, train=train_config)


def untrained_task_policy(
    path: Path, env_id: str = "workbench/PickAndMove-v0", agent: DDPGAgent | None = None
) -> Path:
    """A task policy file (obs 25, goal 3, action 4) at ``path``: ``agent``, untrained by
    default."""
    from workbench.rl.policy_file import save_policy

    config = TrainConfig()
    agent = agent or DDPGAgent(25, 3, 4, config.network, config.ddpg)
    checkpoint = {"agent": agent.state_dict(), "history": [0.0], "epoch": 1, "env_steps": 800}
    save_policy(path, env_id, (25, 3, 4), config, checkpoint)
    return path


@pytest.mark.slow
def test_her_learns_fetch_reach_and_plain_ddpg_does_not():
    with_her = train(reach_run("final", epochs=4), InMemoryContext()).summary
    without = train(reach_run("none", epochs=4), InMemoryContext()).summary
    assert with_her["final/test_success_rate"] >= 0.9
    assert without["final/test_success_auc"] < with_her["final/test_success_auc"] - 0.3
    assert with_her["final/env_steps"] == 4 * 16 * 50


@pytest.mark.slow
def test_logged_metrics_cover_every_epoch():
    ctx = InMemoryContext()
    train(reach_run("final", epochs=2), ctx)
    assert sorted(ctx.metrics) == [1, 2], "epochs count from 1"
    expected = {
        "test/success_rate",
        "train/success_rate",
        "train/critic_loss",
        "train/actor_loss",
        "train/q_mean",
        "explore/random_rate",
        "env_steps",
        "time/wall_s",
        "time/env_steps_per_s",
    }
    assert expected <= set(ctx.metrics[2])
    assert 0.2 < ctx.metrics[2]["explore/random_rate"] < 0.4, "random_eps=0.3 of the actions"


@pytest.mark.parametrize("grip", ["noisy", "policy"])
def test_exploration_noise_leaves_the_grip_to_the_policy_when_asked(grip):
    """``noise.grip="policy"``: every exploratory action, uniform or Gaussian, carries the
    policy's own gripper command, and only the motion is perturbed as before; ``noisy`` (the
    paper) perturbs the gripper command as well."""

    def closing(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return np.tile(np.array([0.1, 0.0, -0.1, -1.0], np.float32), (len(obs), 1))

    def explore(config: NoiseConfig) -> np.ndarray:
        explorer = ActionNoiseExplorer(config, 4, np.random.default_rng(0))
        observations = {"observation": np.zeros((500, 25)), "desired_goal": np.zeros((500, 3))}
        return explorer.act(observations, closing, 0.5)

    paper = explore(NoiseConfig())
    actions = explore(NoiseConfig(grip=grip))
    np.testing.assert_array_equal(actions[:, :3], paper[:, :3])
    grip_commands = actions[:, 3]
    if grip == "policy":
        assert (grip_commands == -1.0).all()
    else:
        assert (grip_commands > -0.5).mean() > 0.1, "uniform random actions open the fingers"


def test_agent_checkpoint_round_trip(tmp_path):
    config = TrainConfig()
    agent = DDPGAgent(10, 3, 4, config.network, config.ddpg)
    agent.obs_norm.update(np.random.default_rng(0).normal(size=(30, 10)))
    path = tmp_path / "agent.pt"
    torch.save(agent.state_dict(), path)
    restored = DDPGAgent(10, 3, 4, config.network, config.ddpg)
    restored.load_state_dict(torch.load(path, weights_only=True))
    obs, goal = np.random.default_rng(1).normal(size=(5, 10)), np.zeros((5, 3))
    assert np.array_equal(agent.act(obs, goal), restored.act(obs, goal))
    actions = agent.act(obs, goal)
    assert np.array_equal(agent.q_value(obs, goal, actions), restored.q_value(obs, goal, actions))


@pytest.mark.slow
def test_envs_on_threads_or_in_processes_give_the_same_run_bit_for_bit():
    """``env_stepping`` changes where the physics runs, nothing else: metrics, checkpointed
    networks and recorded rollouts equal those of the run that steps its envs serially."""
    contexts = []
    for stepping in ("serial", "threads", "processes"):
        config = TrainConfig(
            epochs=2,
            episodes_per_epoch=4,
            cycles=4,
            updates_per_cycle=10,
            eval_episodes=2,
            env_stepping=stepping,
        )
        ctx = InMemoryContext()
        train(TaskRunConfig(env="workbench/PickAndMove-v0", train=config), ctx)
        contexts.append(ctx)
    local = contexts[0]
    assert "poses" in local.arrays["rollouts/epoch0001_train.npz"]
    for parallel in contexts[1:]:
        for epoch in (1, 2):
            results = {k: v for k, v in local.metrics[epoch].items() if not k.startswith("time/")}
            assert results == {k: parallel.metrics[epoch][k] for k in results}
        for key, value in local.checkpoint["agent"]["actor"].items():
            assert torch.equal(value, parallel.checkpoint["agent"]["actor"][key]), key
        assert local.arrays.keys() == parallel.arrays.keys()
        for name, arrays in local.arrays.items():
            for key, value in arrays.items():
                np.testing.assert_array_equal(value, parallel.arrays[name][key], err_msg=name + key)


def test_env_stepping_is_not_part_of_a_runs_identity():
    from workbench.pipeline.profile import task_run_stage

    def identity(stepping: str) -> str:
        run = TaskRunConfig(env="FetchReach-v4", train=TrainConfig(env_stepping=stepping))
        return task_run_stage(run).identity({})

    assert identity("serial") == identity("threads") == identity("processes")


def test_evaluate_a_policy_under_other_env_arguments(tmp_path, capsys):
    """``workbench evaluate`` finds a policy by stage identity, and the env arguments reach
    the evaluation envs: an untrained policy never succeeds, unless every end counts (then no
    episode is missed)."""
    import json

    from tests.conftest import run_cli
    from workbench.rl.policy_file import POLICY_FILE

    identity = "0123456789abcdef"
    path = tmp_path / "home" / "stages" / identity / POLICY_FILE
    path.parent.mkdir(parents=True)
    untrained_task_policy(path)
    base = ["--home", str(tmp_path / "home"), "evaluate", identity, "--episodes", "4", "--json"]
    results = []
    for extra in ([], ["--env-kwarg", "distance_threshold=10"]):
        code, out, _ = run_cli(base + extra, capsys)
        assert code == 0
        results.append(json.loads(out))
    assert results[0]["success_rate"] == 0.0 and results[1]["success_rate"] == 1.0
    assert results[1]["env_kwargs"] == {"distance_threshold": 10}
    # every episode solved: the misses have no height to give, in JSON (no NaN) or in words
    assert results[1]["phases"]["missed_above_goal_m"] is None
    code, out, _ = run_cli([*base[:-1], "--env-kwarg", "distance_threshold=10"], capsys)
    assert code == 0 and "none missed" in out and "nan" not in out
    code, _, err = run_cli(base[:3] + ["fedcba9876543210"], capsys)
    assert code == 2 and "no policy file for 'fedcba9876543210'" in err
    code, _, err = run_cli(base + ["--env-kwarg", "reach=1"], capsys)
    assert code == 2 and "takes no argument 'reach'" in err


def test_evaluate_shows_the_env_arguments_in_effect_and_refuses_a_silent_override(tmp_path, capsys):
    """On Put A inside B the test variant starts every episode on the table: asking for
    in-hand starts under it is an error naming both values; --variant train applies the
    argument alone, --force over the variant; every result names the value the env holds."""
    import json

    from tests.conftest import run_cli
    from workbench.envs.registry import make_env
    from workbench.rl.policy_file import POLICY_FILE

    path = untrained_task_policy(tmp_path / POLICY_FILE, "workbench/PutAInsideB-v0")
    base = ["--home", str(tmp_path / "home"), "evaluate", str(path), "--episodes", "2"]
    in_hand = ["--env-kwarg", "in_hand_probability=1"]

    code, _, err = run_cli(base + in_hand, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "in_hand_probability=1 conflicts with the test variant" in err
    assert "sets in_hand_probability=0.0" in err

    def held(variant: str) -> float:
        env = make_env("workbench/PutAInsideB-v0", variant=variant)
        return env.unwrapped.task.in_hand_probability

    for extra, expected in (
        ([], held("test")),
        (["--variant", "train"], held("train")),
        (["--variant", "train", *in_hand], 1),
        ([*in_hand, "--force"], 1),
    ):
        code, out, err = run_cli([*base, "--json", *extra], capsys)
        assert code == 0, err
        result = json.loads(out)
        assert result["env_kwargs"]["in_hand_probability"] == expected, extra
        low, high = result["interval_95"]
        assert 0.0 <= low <= result["success_rate"] <= high <= 1.0 and high > 0
    code, out, _ = run_cli(base, capsys)
    assert code == 0 and "{'in_hand_probability': 0.0}" in out
    assert held("test") == 0.0 and held("train") == 0.5


def test_a_run_logs_the_env_arguments_its_train_and_test_envs_hold():
    """Trained with in-hand starts on Put A inside B: the training envs hold them, the
    test envs the variant's table starts, and the logged params say so."""
    config = TrainConfig(epochs=1, episodes_per_epoch=2, cycles=1, updates_per_cycle=1)
    run = TaskRunConfig(
        env="workbench/PutAInsideB-v0",
        env_kwargs={"in_hand_probability": 1.0},
        train=config.model_copy(update={"eval_episodes": 2}),
    )
    ctx = InMemoryContext()
    train(run, ctx)
    logged = ctx.params
    assert logged["env_kwargs_in_effect.train"] == {"in_hand_probability": 1.0}
    assert logged["env_kwargs_in_effect.test"] == {"in_hand_probability": 0.0}


def test_evaluate_places_each_episode_and_sets_the_critic_against_the_return(tmp_path, capsys):
    """An untrained policy from in-hand starts: every episode starts holding the object (so
    reached and held), none solves it, and the return got is that of 50 steps of -1."""
    import json

    from tests.conftest import run_cli
    from workbench.rl.policy_file import POLICY_FILE

    path = untrained_task_policy(tmp_path / POLICY_FILE)
    args = ["--home", str(tmp_path / "home"), "evaluate", str(path), "--episodes", "4", "--json"]
    rows = tmp_path / "episodes.csv"
    args += ["--episodes-csv", str(rows)]
    code, out, err = run_cli([*args, "--env-kwarg", "in_hand_probability=1"], capsys)
    assert code == 0, err
    phases = json.loads(out)["phases"]
    # the episodes' rows are what the medians and fractions summarise
    table = pd.read_csv(rows, index_col="episode")
    assert len(table) == 4 and table["held"].all() and not table["solved"].any()
    assert table["last_to_goal_m"].median() == pytest.approx(phases["last_to_goal_m"])
    assert table["above_goal_at_end_m"].median() == pytest.approx(phases["missed_above_goal_m"])
    # the last distance is the object's end to the episode's goal
    end = table[[f"object_end_{a}" for a in "xyz"]].to_numpy()
    goal = table[[f"goal_{a}" for a in "xyz"]].to_numpy()
    assert np.linalg.norm(end - goal, axis=1) == pytest.approx(table["last_to_goal_m"], abs=1e-6)
    assert phases["reached"] == phases["held"] == 1.0
    assert phases["solved"] == phases["solved_once"] == 0.0
    assert phases["closest_approach_m"] < 0.04
    # unsolved: every episode ends beyond Pick and Move's 3 cm
    assert (
        0.0 <= phases["closest_to_goal_m"] <= phases["last_to_goal_m"]
        and phases["last_to_goal_m"] > 0.03
    )
    # every episode a miss: its height off the goal is at most its distance, median for median
    assert 0.0 < abs(phases["missed_above_goal_m"]) <= phases["last_to_goal_m"]
    assert -1.0 <= phases["heading_to_object"] <= 1.0 and -1.0 <= phases["heading_to_goal"] <= 1.0
    never = -sum(TrainConfig().ddpg.gamma ** t for t in range(50))
    assert phases["return_start"] == pytest.approx(never, rel=1e-5)
    assert np.isfinite(phases["q_start"])


def test_evaluate_explore_acts_through_the_noise_that_drops_what_is_held(tmp_path, capsys):
    """A policy that keeps its fingers closed and its hand still holds an in-hand object to
    the end; acting through the paper's noise (--explore) it drops it, since a uniform random
    action opens the fingers; with the gripper left to the policy (--noise grip=policy) it
    holds on. --noise without --explore, and a field the noise lacks, are errors."""
    import json

    from tests.conftest import run_cli
    from workbench.rl.policy_file import POLICY_FILE

    agent = DDPGAgent(25, 3, 4, TrainConfig().network, TrainConfig().ddpg)
    with torch.no_grad():
        agent.actor.head.weight.zero_()
        agent.actor.head.bias.copy_(torch.tensor([0.0, 0.0, 0.0, -5.0]))  # fingers closed
    path = untrained_task_policy(tmp_path / POLICY_FILE, agent=agent)
    args = ["--home", str(tmp_path / "home"), "evaluate", str(path), "--episodes", "6"]
    args += ["--variant", "train", "--env-kwarg", "in_hand_probability=1", "--json"]

    def held_steps(*extra: str) -> float:
        code, out, err = run_cli([*args, *extra], capsys)
        assert code == 0, err
        result = json.loads(out)
        assert (result["exploration_noise"] is None) == (not extra)
        return result["phases"]["held_steps"]

    still, noisy, gripping = (
        held_steps(),
        held_steps("--explore"),
        held_steps("--explore", "--noise", "grip=policy"),
    )
    assert still > 0.9 and gripping > 0.9 and noisy < 0.6, (still, noisy, gripping)
    code, _, err = run_cli([*args, "--noise", "grip=policy"], capsys)
    assert code == 2 and "--noise grip=policy needs --explore" in err
    code, _, err = run_cli([*args, "--explore", "--noise", "grips=policy"], capsys)
    assert code == 2 and "grips" in err and len(err.strip().splitlines()) == 1


def test_evaluate_keeps_the_runs_own_env_arguments_unless_told_otherwise(tmp_path, capsys):
    """A task run's stage trained with xy_threshold=0.065 (the authors' code): evaluating it
    by identity applies that, as its own test envs did; an --env-kwarg replaces it. A skill's
    stage folder (another manifest) lends nothing."""
    import json

    from tests.conftest import run_cli
    from workbench.pipeline.artifacts import MANIFEST
    from workbench.pipeline.profile import task_run_stage
    from workbench.pipeline.stages import TASK_RUN_KIND
    from workbench.rl.policy_file import POLICY_FILE

    run = TaskRunConfig(env="workbench/PutAInsideB-v0", env_kwargs={"xy_threshold": 0.065})
    assert task_run_stage(run).kind == TASK_RUN_KIND
    home = tmp_path / "home"
    kinds = (("0123456789abcdef", TASK_RUN_KIND), ("fedcba9876543210", "skill.fit"))
    for identity, kind in kinds:
        folder = home / "stages" / identity
        folder.mkdir(parents=True)
        untrained_task_policy(folder / POLICY_FILE, run.env)
        manifest = {"kind": kind, "config": run.model_dump(mode="json")}
        (folder / MANIFEST).write_text(json.dumps(manifest))

    def evaluated(identity: str, *extra: str) -> dict:
        args = ["--home", str(home), "evaluate", identity, "--episodes", "2", "--json", *extra]
        code, out, err = run_cli(args, capsys)
        assert code == 0, err
        return json.loads(out)

    own = evaluated("0123456789abcdef")
    assert own["env_kwargs"]["xy_threshold"] == 0.065
    assert own["env_kwargs_of_run"] == {"xy_threshold": 0.065}
    mine = evaluated("0123456789abcdef", "--env-kwarg", "xy_threshold=0.05")
    assert mine["env_kwargs"]["xy_threshold"] == 0.05
    other = evaluated("fedcba9876543210")
    assert other["env_kwargs_of_run"] == {} and "xy_threshold" not in other["env_kwargs"]


def test_a_named_list_of_starts_is_the_same_whatever_the_policy_and_the_envs():
    """``start_seeds``: episode k starts from the env seeded with the list's k-th seed, so
    two policies, one stepped on two envs and one on three, meet the same five starts; another
    list seed gives other starts."""
    from workbench.rl.config import DDPGConfig, NetworkConfig
    from workbench.rl.trainer import evaluate, start_seeds
    from workbench.rl.vec_env import LockstepGoalEnvs

    def first_observations(n_envs: int, list_seed: int, torch_seed: int) -> np.ndarray:
        torch.manual_seed(torch_seed)
        envs = LockstepGoalEnvs("workbench/PickAndMove-v0", n_envs, seed=n_envs, horizon=3)
        agent = DDPGAgent(
            envs.obs_dim, envs.goal_dim, envs.action_dim, NetworkConfig(), DDPGConfig()
        )
        seen: list[dict[str, np.ndarray]] = []
        evaluate(agent, envs, 5, seen, starts=start_seeds(list_seed, 5, n_envs))
        envs.close()
        return np.array([episode["observation"][0] for episode in seen])

    two, three = first_observations(2, 7, 0), first_observations(3, 7, 1)
    np.testing.assert_array_equal(two, three)
    assert not np.allclose(two, first_observations(2, 8, 0))


def test_a_policy_file_acts_from_python_as_the_docs_show(tmp_path):
    import gymnasium as gym
    import numpy as np

    import workbench
    from workbench.rl.policy_file import save_policy

    config = TrainConfig()
    agent = DDPGAgent(10, 3, 4, config.network, config.ddpg)
    checkpoint = {"agent": agent.state_dict(), "history": [0.0], "epoch": 3, "env_steps": 8}
    save_policy(tmp_path / "policy.pt", "FetchReach-v4", (10, 3, 4), config, checkpoint)
    policy = workbench.load_policy(tmp_path / "policy.pt")
    assert (policy.env_id, policy.epoch) == ("FetchReach-v4", 3)
    env = gym.make(policy.env_id)
    observation, _ = env.reset(seed=0)
    action, state = policy.predict(observation, deterministic=True)  # SB3's shape
    assert state is None and action.shape == (4,) and np.all(np.abs(action) <= 1)
    env.step(action)
    expected = agent.act(observation["observation"][None], observation["desired_goal"][None])[0]
    assert np.array_equal(action, expected)
    batch = {key: np.stack([observation[key]] * 3) for key in ("observation", "desired_goal")}
    assert policy.predict(batch)[0].shape == (3, 4)
    env.close()


def test_a_task_run_keeps_its_best_epochs_policy_and_evaluate_best_reads_it(tmp_path, capsys):
    """``best_policy.pt`` holds the agent of the first epoch with the highest test success
    (the zoo's best_model); ``evaluate --best`` tests it; a run without one is one line."""
    import json

    from tests.conftest import run_cli
    from workbench.rl.policy_file import BEST_POLICY_FILE, POLICY_FILE, read_policy

    home = tmp_path / "home"
    tiny = ["episodes_per_epoch=2", "cycles=2", "updates_per_cycle=5", "eval_episodes=4"]
    args = ["--home", str(home), "train", "--env", "FetchReach-v4", "--epochs", "4", *tiny]
    code, _, err = run_cli(args, capsys)
    assert code == 0, err
    (folder,) = [f for f in (home / "stages").iterdir() if (f / POLICY_FILE).is_file()]
    last, best = read_policy(folder / POLICY_FILE), read_policy(folder / BEST_POLICY_FILE)
    history = last["history"]
    first_best = int(np.argmax(history)) + 1  # argmax: the first of ties
    assert best["epoch"] == first_best and best["history"] == history[:first_best]
    same = all(
        torch.equal(value, last["agent"]["actor"][key])
        for key, value in best["agent"]["actor"].items()
    )
    assert same == (first_best == len(history)), "the best epoch's weights, not the last's"
    evaluate = ["--home", str(home), "evaluate", folder.name, "--episodes", "2", "--json"]
    code, out, err = run_cli([*evaluate, "--best"], capsys)
    assert code == 0 and 0.0 <= json.loads(out)["success_rate"] <= 1.0, err
    (folder / BEST_POLICY_FILE).unlink()
    code, _, err = run_cli([*evaluate, "--best"], capsys)
    assert code == 2 and "no best policy for" in err and "drop --best" in err


@pytest.mark.parametrize(("epoch", "history"), [(999, None), (1, [0.5, 0.5])])
def test_a_checkpoint_claiming_progress_the_run_cannot_have_made_is_refused(epoch, history):
    """A checkpoint edited to claim epoch 999 of a 2-epoch run (or a history of another
    length) fails the run with the reason, instead of publishing it finished untrained."""

    def reach(epochs: int) -> TaskRunConfig:
        budget = TrainConfig(
            epochs=epochs, episodes_per_epoch=2, cycles=1, updates_per_cycle=1, eval_episodes=2
        )
        return TaskRunConfig(env="FetchReach-v4", method="her", train=budget)

    ctx = InMemoryContext()
    train(reach(1), ctx)
    assert ctx.checkpoint is not None and ctx.checkpoint["epoch"] == 1
    ctx.checkpoint["epoch"] = epoch
    if history is not None:
        ctx.checkpoint["history"] = history
    with pytest.raises(ValueError, match=f"claims epoch {epoch} of this 2-epoch run"):
        train(reach(2), ctx)


class EpochCounter(Callback):
    """A user's callback: counts the epochs it saw, in the checkpoint across a resume."""

    def __init__(self) -> None:
        self.seen: list[tuple[int, float]] = []
        self.before = 0

    def on_epoch_logged(self, loop, end) -> None:
        self.seen.append((end.epoch + 1, end.metrics["test/success_rate"]))

    def state_dict(self) -> dict:
        return {"counted": self.before + len(self.seen)}

    def load_state_dict(self, state: dict) -> None:
        self.before = state["counted"]


def test_a_users_callback_sees_each_logged_epoch_and_resumes_from_the_checkpoint():
    run = TaskRunConfig(
        env="FetchReach-v4",
        train=TrainConfig(epochs=2, episodes_per_epoch=2, cycles=2, eval_episodes=2),
    ).method_run()
    ctx = InMemoryContext()
    counter = EpochCounter()
    StepTrainer(run.spec, ctx, partial(explorer_for_run, run)).learn([counter])
    assert counter.seen == [(step, ctx.metrics[step]["test/success_rate"]) for step in (1, 2)]
    assert ctx.checkpoint is not None and ctx.checkpoint["counted"] == 2
    longer = replace(
        run, spec=replace(run.spec, train=run.spec.train.model_copy(update={"epochs": 3}))
    )
    resumed = EpochCounter()
    StepTrainer(longer.spec, ctx, partial(explorer_for_run, longer)).learn([resumed])
    assert resumed.before == 2 and [epoch for epoch, _ in resumed.seen] == [3]
    assert ctx.checkpoint["counted"] == 3 and sorted(ctx.metrics) == [1, 2, 3]

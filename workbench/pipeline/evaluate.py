"""Evaluating a trained policy again, under start and goal distributions of one's choosing.

A run's logged test success answers "how good is it on the paper's test variant"; this answers
the next questions, e.g. which starts it fails on (``in_hand_probability=0`` against ``1``),
on fresh seeds and as many episodes as asked for.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from workbench.config import apply_overrides, validate
from workbench.envs.phases import (
    PHASES,
    closest_approach,
    distance_to_goal,
    episode_phases,
    heading,
    height_above_goal,
    held,
)
from workbench.envs.registry import (
    TASK_ENVS,
    check_env_id,
    check_env_kwargs,
    env_arguments_in_effect,
    variant_env_kwargs,
)
from workbench.envs.robot import ObservationLayout
from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.machine import one_torch_thread
from workbench.methods import METHODS
from workbench.methods.her.explorer import ActionNoiseExplorer
from workbench.pipeline.artifacts import MANIFEST, read_json
from workbench.pipeline.stages import TASK_RUN_KIND
from workbench.rl.config import NoiseConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.policy_file import (
    BEST_POLICY_FILE,
    POLICY_FILE,
    agent_from_payload,
    read_policy,
)
from workbench.rl.trainer import evaluate, start_seeds
from workbench.rl.vec_env import LockstepGoalEnvs, surplus_videos
from workbench.run_config import TaskRunConfig
from workbench.skills.loaded import SkillLibrary
from workbench.tracking import HASH_TAG, check_reachable

STAGE_IDENTITY = re.compile(r"[0-9a-f]{16}")
MLFLOW_RUN_ID = re.compile(r"[0-9a-f]{32}")
RUN_NAME = re.compile(r"\S+ s\d+ \S+")
"""A task run's MLflow run name (``stage.stage_label``): line, seed, task."""


def _identity_of_run_named(home: Home, name: str) -> str:
    """The stage identity of the finished task runs named ``name`` in the home's MLflow store;
    a one-line error where none is, or where runs of two identities share it (two experiments
    or profiles: their identities are listed, and either one is taken)."""
    from mlflow import MlflowClient

    if not home.has_tracking_store():
        raise WorkbenchInputError(f"no MLflow run named '{name}' in {home.root} (no runs yet)")
    check_reachable(home.tracking_uri)
    client = MlflowClient(home.tracking_uri)
    experiments = [e.experiment_id for e in client.search_experiments()]
    runs = client.search_runs(
        experiments, f"attributes.run_name = '{name}' AND attributes.status = 'FINISHED'"
    )
    identities = sorted({r.data.tags[HASH_TAG] for r in runs if HASH_TAG in r.data.tags})
    if not identities:
        raise WorkbenchInputError(
            f"no finished task run named '{name}' in {home.root}: `workbench runs list` shows "
            "the runs, their names and identities"
        )
    if len(identities) > 1:
        raise WorkbenchInputError(
            f"runs of {len(identities)} stages are named '{name}' (identities "
            f"{', '.join(identities)}): give the identity of the one to evaluate"
        )
    return identities[0]


def find_policy(home: Home, reference: str, best: bool = False) -> Path:
    """The policy file of ``reference``: a path to it, a stage identity (``HOME/stages/ID``),
    the MLflow run id of a task run's stage, or its run name (``herlase-K1 s0 PickAndMove``, as
    MLflow and the pipeline's summary show it); with ``best``, the run's ``best_policy.pt``
    (beside a given path's file) rather than its last epoch's."""
    if MLFLOW_RUN_ID.fullmatch(reference):
        from mlflow import MlflowClient

        if not home.has_tracking_store():
            raise WorkbenchInputError(f"no MLflow run '{reference}' in {home.root} (no runs yet)")
        check_reachable(home.tracking_uri)
        try:
            run = MlflowClient(home.tracking_uri).get_run(reference)
        except Exception:
            raise WorkbenchInputError(f"no MLflow run '{reference}' in {home.root}") from None
        reference = run.data.tags.get(HASH_TAG, reference)
    elif RUN_NAME.fullmatch(reference) and not Path(reference).exists():
        reference = _identity_of_run_named(home, reference)
    if STAGE_IDENTITY.fullmatch(reference):
        path = home.stages / reference / POLICY_FILE
    else:
        path = Path(reference)
    if best:
        path = path.with_name(BEST_POLICY_FILE)
        if not path.is_file():
            raise WorkbenchInputError(
                f"no best policy for '{reference}' (looked for {path}): a run finished before "
                "the workbench kept one has only its last policy; drop --best"
            )
    if not path.is_file():
        raise WorkbenchInputError(
            f"no policy file for '{reference}' (looked for {path}); give a task run's stage "
            "identity, its MLflow run id, or a path to a policy.pt"
        )
    return path


# the actor sees a batch of a few states a step: on a second intra-op thread, beside two
# training runs on 2 cores, 20 episodes took 71 s instead of 10.5
@one_torch_thread()
def evaluate_policy(
    path: Path,
    episodes: int,
    seed: int,
    variant: str,
    env_kwargs: dict[str, Any],
    n_envs: int = 2,
    force: bool = False,
    video: Path | None = None,
    noise: NoiseConfig | None = None,
    starts_seed: int | None = None,
    episodes_csv: Path | None = None,
) -> dict[str, Any]:
    """Test success of the policy in ``path`` on ``episodes`` fresh episodes of its env;
    ``env_kwargs`` are checked against that env and the variant before any episode runs (see
    ``variant_env_kwargs``). The result names the arguments in effect, read back from the
    env. A PAS or HER-PAS policy (its actions choose skills) is run with the skill library its
    stage trained with. With ``video`` (a folder) every episode is also written as an MP4.
    With ``noise`` the policy acts as HER's exploration does in training, through that action
    noise, so one can see what the noise does to what the policy can do. With ``starts_seed``
    a task policy meets the seeded list of starts ``start_seeds`` names: the same starts for
    every policy given the same seed, a PAS policy's too. With ``episodes_csv`` (a file) a
    task policy's episodes are also written there, one row each (``episode_table``)."""
    payload = read_policy(path)
    env_id = payload["env"]
    try:
        check_env_id(env_id)
    except ValueError as error:
        raise WorkbenchInputError(f"policy '{path}' is of env '{env_id}': {error}") from None
    try:
        check_env_kwargs(env_id, env_kwargs)
    except ValueError as error:
        raise WorkbenchInputError(str(error)) from None
    run = stage_run(path)
    # a PAS or HER-PAS run: its policy chooses skills, its method says how it is played
    skills_run = run if run is not None and METHODS[run.method].evaluate is not None else None
    if episodes_csv is not None and env_id not in TASK_ENVS:
        raise WorkbenchInputError(
            f"--episodes-csv needs a task policy; '{path}' is of {env_id}, a skill"
        )
    trained = dict(run.env_kwargs) if run is not None else {}
    # the run's own arguments (authors-code's 6.5 cm, say) hold unless yours or the variant's
    # replace them, as in the run's own test envs
    effective = {**trained, **variant_env_kwargs(env_id, variant, env_kwargs, force)}
    # the variant is applied here, once: the envs are made with the arguments in effect
    envs = LockstepGoalEnvs(
        env_id, n_envs, seed, variant="train", env_kwargs=effective, video=video
    )
    in_effect = env_arguments_in_effect(envs.reference, effective)
    seen: list[dict[str, np.ndarray]] | None = [] if env_id in TASK_ENVS else None
    phases = None
    starts = None if starts_seed is None else start_seeds(starts_seed, episodes, n_envs)
    agent: DDPGAgent
    try:
        if skills_run is not None:
            if noise is not None:
                raise WorkbenchInputError(
                    f"policy '{path}' chooses skills (a PAS policy): exploration noise acts on "
                    "policies over primitive actions"
                )
            agent, success = _evaluate_meta_controller(
                path, payload, envs, episodes, skills_run, seen, starts
            )
        else:
            expected = [envs.obs_dim, envs.goal_dim, envs.action_dim]
            if run is None and payload["dims"][2] != envs.action_dim:
                raise WorkbenchInputError(
                    f"policy '{path}' acts in {payload['dims'][2]} dimensions, {env_id} in "
                    f"{envs.action_dim}: a PAS policy chooses skills and is evaluated from its "
                    "finished stage folder (its manifest names the skill library); give its "
                    "stage identity or MLflow run id"
                )
            if payload["dims"] != expected:
                raise WorkbenchInputError(
                    f"policy '{path}' takes dims {payload['dims']} (obs, goal, action), but its "
                    f"env {env_id} has {expected}: a policy of another env"
                )
            agent = agent_from_payload(payload)
            explorer = (
                None
                if noise is None
                else ActionNoiseExplorer(noise, envs.action_dim, np.random.default_rng(seed))
            )
            success, _ = evaluate(agent, envs, episodes, seen, explorer, starts)
        if seen is not None:
            phases = _phases(seen, agent)
            if episodes_csv is not None:
                episode_table(seen).to_csv(episodes_csv, index_label="episode")
    finally:
        envs.close()
    if video is not None:  # the last round's episodes past the count are not the evaluation's
        for surplus in surplus_videos(video, seed, n_envs, episodes):
            surplus.unlink(missing_ok=True)
    return {
        "policy": str(path),
        "env": env_id,
        "variant": variant,
        "env_kwargs": in_effect,
        "env_kwargs_asked": env_kwargs,
        "env_kwargs_of_run": trained,
        "episodes": episodes,
        "seed": seed,
        "trained_epochs": payload.get("epoch"),
        "exploration_noise": None if noise is None else dict(noise),
        "success_rate": success,
        "successes": round(success * episodes),
        "interval_95": list(wilson_interval(round(success * episodes), episodes)),
        "phases": phases,
        "videos": sorted(str(p) for p in video.glob("*.mp4")) if video is not None else [],
        "episodes_csv": None if episodes_csv is None else str(episodes_csv),
    }


def episode_table(seen: list[dict[str, np.ndarray]]) -> pd.DataFrame:
    """One row per episode: its goal, the object's start and end (m), the object's least and
    last distance to the goal and its height above the goal at the end (m), and whether it
    got to each phase (``episode_phases``): the rows ``evaluate``'s medians summarise, for
    questions they cannot answer (which goals does it miss?)."""
    observations = np.stack([episode["observation"] for episode in seen])
    goals = np.stack([episode["desired_goal"] for episode in seen])
    solved = np.stack([episode["success"] for episode in seen])
    objects = observations[..., ObservationLayout.OBJECT_POS]
    to_goal = distance_to_goal(observations, goals)
    columns: dict[str, np.ndarray] = {}
    for axis, name in enumerate("xyz"):
        columns[f"goal_{name}"] = goals[:, 0, axis]
        columns[f"object_start_{name}"] = objects[:, 0, axis]
        columns[f"object_end_{name}"] = objects[:, -1, axis]
    columns["closest_to_goal_m"] = to_goal.min(-1)
    columns["last_to_goal_m"] = to_goal[:, -1]
    columns["above_goal_at_end_m"] = height_above_goal(observations, goals)[:, -1]
    phases = episode_phases(observations, solved)
    columns.update({name: phases[name] for name in PHASES})
    return pd.DataFrame(columns)


def _phases(seen: list[dict[str, np.ndarray]], agent: DDPGAgent) -> dict[str, float | None]:
    """The fraction of episodes that reached, held and lifted the object and solved the task
    (``episode_phases``); the fraction of steps after which the object was held; the median
    closest approach (m); the object's median least and last distance to the goal (m) and its
    median height above the goal at the end of the episodes not solved (m; None when every
    episode is solved); where
    the gripper headed over the first steps (mean cosines, ``heading``); and the critic's
    value of each first state under the policy, Q(s0, pi(s0)), beside the discounted return
    the episode then got (reward -1 at every step not solved): a critic far above that return
    believes in a success the policy never has."""
    observations = np.stack([episode["observation"] for episode in seen])
    goals = np.stack([episode["desired_goal"] for episode in seen])
    solved = np.stack([episode["success"] for episode in seen])
    phases = episode_phases(observations, solved)
    headed = heading(observations, goals)
    to_goal = distance_to_goal(observations, goals)
    missed = solved[:, -1] == 0
    first, first_goals = observations[:, 0], goals[:, 0]
    q = agent.q_value(first, first_goals, agent.act(first, first_goals))
    discounts = agent.config.gamma ** np.arange(solved.shape[1])
    return {
        **{name: float(got.mean()) for name, got in phases.items()},
        "held_steps": float(held(observations[:, 1:]).mean()),
        "closest_approach_m": float(np.median(closest_approach(observations))),
        "closest_to_goal_m": float(np.median(to_goal.min(-1))),
        "last_to_goal_m": float(np.median(to_goal[:, -1])),
        "missed_above_goal_m": _median(height_above_goal(observations, goals)[missed, -1]),
        "heading_to_object": float(headed["to_object"].mean()),
        "heading_to_goal": float(headed["to_goal"].mean()),
        "q_start": float(q.mean()),
        "return_start": float(((solved - 1.0) * discounts).sum(1).mean()),
    }


def _median(values: np.ndarray) -> float | None:
    """The median of ``values``, None for none (no episode of that kind): JSON has no NaN."""
    return float(np.median(values)) if len(values) else None


def exploration_noise(path: Path, overrides: list[str]) -> NoiseConfig:
    """The action noise a policy's run trained with (``train.noise`` of the manifest of the
    stage folder it lies in; the paper's for a policy file elsewhere), with ``overrides``
    (``random_eps=0``, ``grip=policy``) applied and validated."""
    run = stage_run(path)
    trained = run.train.noise if run is not None else NoiseConfig()
    return validate(NoiseConfig, apply_overrides(trained.model_dump(), overrides))


def stage_run(path: Path) -> TaskRunConfig | None:
    """The task run whose finished stage folder holds the policy ``path`` (None for a policy
    file elsewhere, or a skill's: a manifest of another stage kind)."""
    manifest = path.parent / MANIFEST
    if not manifest.is_file():
        return None
    stage = read_json(manifest)
    if stage.get("kind") != TASK_RUN_KIND:
        return None
    return TaskRunConfig.model_validate(stage["config"])


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = (
        z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    )
    return max(0.0, centre - half), min(1.0, centre + half)


def _evaluate_meta_controller(
    path: Path,
    payload: dict[str, Any],
    envs: LockstepGoalEnvs,
    episodes: int,
    run: TaskRunConfig,
    seen: list[dict[str, np.ndarray]] | None,
    starts: np.ndarray | None,
) -> tuple[DDPGAgent, float]:
    """A policy that chooses skills (PAS) and its success, played by its method's
    ``evaluate``: its ``run`` (``stage_run``) and skill library come from the manifest of the
    stage folder it lies in (the library's stages looked up beside it, by identity)."""
    stage = read_json(path.parent / MANIFEST)
    inputs = {
        name: path.parent.parent / Path(folder).name for name, folder in stage["inputs"].items()
    }
    play = METHODS[run.method].evaluate
    assert play is not None, "a method that plays its own policy"
    library = SkillLibrary.from_stage_outputs(inputs)
    return play(run.method_run(library), payload, envs, episodes, seen, starts)

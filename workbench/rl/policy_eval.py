"""Evaluating a trained policy again, under start and goal distributions of one's choosing.

A run's logged test success answers "how good is it on the paper's test variant"; this answers
the next questions, e.g. which starts it fails on (``in_hand_probability=0`` against ``1``),
on fresh seeds and as many episodes as asked for.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from workbench.envs.registry import check_env_kwargs
from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.rl.policy_file import POLICY_FILE, load_agent
from workbench.rl.trainer import evaluate
from workbench.rl.vec_env import LockstepGoalEnvs

STAGE_IDENTITY = re.compile(r"[0-9a-f]{16}")
MLFLOW_RUN_ID = re.compile(r"[0-9a-f]{32}")


def find_policy(home: Home, reference: str) -> Path:
    """The policy file of ``reference``: a path to it, a stage identity (``HOME/stages/ID``),
    or the MLflow run id of a task run's stage."""
    if MLFLOW_RUN_ID.fullmatch(reference):
        from mlflow import MlflowClient

        from workbench.tracking import HASH_TAG

        try:
            run = MlflowClient(home.tracking_uri).get_run(reference)
        except Exception:
            raise WorkbenchInputError(f"no MLflow run '{reference}' in {home.root}") from None
        reference = run.data.tags.get(HASH_TAG, reference)
    if STAGE_IDENTITY.fullmatch(reference):
        path = home.stages / reference / POLICY_FILE
    else:
        path = Path(reference)
    if not path.is_file():
        raise WorkbenchInputError(
            f"no policy file for '{reference}' (looked for {path}); give a task run's stage "
            "identity, its MLflow run id, or a path to a policy.pt"
        )
    return path


def evaluate_policy(
    path: Path,
    episodes: int,
    seed: int,
    variant: str,
    env_kwargs: dict[str, Any],
    n_envs: int = 2,
) -> dict[str, Any]:
    """Test success of the policy in ``path`` on ``episodes`` fresh episodes of its env;
    ``env_kwargs`` are checked against that env before any episode runs."""
    agent, payload = load_agent(path)
    env_id = payload["env"]
    try:
        check_env_kwargs(env_id, env_kwargs)
    except ValueError as error:
        raise WorkbenchInputError(str(error)) from None
    envs = LockstepGoalEnvs(env_id, n_envs, seed, variant=variant, env_kwargs=env_kwargs)
    if envs.action_dim != payload["dims"][2]:
        envs.close()
        raise WorkbenchInputError(
            f"policy '{path}' acts in {payload['dims'][2]} dimensions, {env_id} in "
            f"{envs.action_dim}: a PAS policy chooses skills, and is evaluated by its run only"
        )
    success, _ = evaluate(agent, envs, episodes)
    envs.close()
    return {
        "policy": str(path),
        "env": env_id,
        "variant": variant,
        "env_kwargs": env_kwargs,
        "episodes": episodes,
        "seed": seed,
        "trained_epochs": payload.get("epoch"),
        "success_rate": success,
    }

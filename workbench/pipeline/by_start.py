"""Test success of a profile's finished task runs split by where an episode starts: with the
object on the table, or already in the gripper (``in_hand_probability`` 0 and 1); a task
without in-hand starts (Take A out of B) from its own.

A run's logged test success mixes the two starts on Pick and Move (half of each) and the
paper's claim is about the first: a policy that solves every in-hand start and no table start
scores 0.5. ``workbench report PROFILE --by-start N`` evaluates each final policy on N
training-variant episodes from each start and adds the table to the report: the same N starts
for every policy of a task, a list of env seeds drawn from ``--starts-seed`` (0 unless told;
``evaluate_policy``'s ``starts_seed``), whatever the policy or its number of envs.

A finished policy and its starts do not change, so each result is logged as metrics of the
run's MLflow run (``by_start/<N>-episodes-seed-<S>/<start>/<field>``, beside its curves) and
read back on the next report instead of evaluated again; a bundle exported from the home
carries them with the run's other metrics.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import pandas as pd

from workbench.envs.registry import check_env_kwargs
from workbench.home import Home
from workbench.pipeline.evaluate import evaluate_policy
from workbench.rl.policy_file import POLICY_FILE
from workbench.run_config import method_label
from workbench.tracking import Tracker

STARTS = {"from the table": 0.0, "in hand": 1.0}
"""Each start's ``in_hand_probability``."""
OWN_STARTS = "its own starts"
"""The one start of a task without in-hand starts (Take A out of B: in the container) or of
another env, evaluated as the env draws it."""
PHASES = ("reached", "held", "lifted", "solved_once")
"""The episode phases (``evaluate``'s ``phases``) kept beside each success rate;
``solved_once`` is the success rate under the paper's test, where an episode ends at its
first success."""
LOGGED = ("success", "success_low", "success_high", "episodes", *PHASES)
"""A row's figures, as the run's metrics hold them."""


def splits_starts(env_id: str) -> bool:
    """Whether the task starts some episodes with the object in hand (Pick and Move, Put A
    inside B, Stack A on B)."""
    try:
        check_env_kwargs(env_id, {"in_hand_probability": 0.0})
    except ValueError:
        return False
    return True


def starts_of(env_id: str) -> dict[str, dict[str, float]]:
    """The starts a final policy of ``env_id`` is evaluated from, each with its env
    arguments."""
    if splits_starts(env_id):
        return {start: {"in_hand_probability": p} for start, p in STARTS.items()}
    return {OWN_STARTS: {}}


def success_by_start(
    home: Home,
    tracker: Tracker,
    runs: Mapping[str, tuple[str, dict[str, str]]],
    episodes: int,
    seed: int = 0,
    progress: Callable[[str], None] = lambda line: None,
) -> pd.DataFrame:
    """One row per (finished task run, start: ``starts_of`` its task), for ``runs`` by
    stage identity (``cached_task_runs``: its MLflow run in ``tracker`` and its tags): its
    success rate on ``episodes`` fresh episodes, the 95 % Wilson interval, the fractions of
    episodes that reached, held and lifted the object, and the success rate under the paper's
    test (``solved_once``). A result the run already holds is read
    back; each new one is logged there."""
    rows = []
    for identity, (run_id, tags) in runs.items():
        logged = tracker.client.get_run(run_id).data.metrics
        for start, env_kwargs in starts_of(tags["task"]).items():
            prefix = metric_prefix(episodes, seed, start)
            row = logged_row(logged, prefix)
            if row is None:
                result = evaluate_policy(
                    home.stages / identity / POLICY_FILE,
                    episodes,
                    seed,
                    "train",
                    env_kwargs,
                    starts_seed=seed,
                )
                row = result_figures(result)
                figures = {prefix + k: v for k, v in row.items() if v is not None}
                tracker.log_metrics(run_id, figures, 0)
            rows.append(start_row(row, tags, start, identity))
            progress(
                f"{tags['task']} {rows[-1]['method']} seed {tags['seed']} {start}: "
                f"{row['success']:.3f}"
            )
    return pd.DataFrame(rows)


def metric_prefix(episodes: int, seed: int, start: str) -> str:
    """Where a run's metrics hold its result from ``start`` on ``episodes`` starts of ``seed``:
    ``by_start/200-episodes-seed-0/from_the_table/``."""
    return f"by_start/{episodes}-episodes-seed-{seed}/{start.replace(' ', '_')}/"


def logged_row(metrics: Mapping[str, float], prefix: str) -> dict[str, Any] | None:
    """The figures of a result logged under ``prefix`` among a run's ``metrics``, or None when
    it holds none, or one logged before every phase was kept (a PAS policy's before its
    episodes were kept, one before ``solved_once``): it is evaluated again."""
    if not all(prefix + field in metrics for field in ("success", *PHASES)):
        return None
    row: dict[str, Any] = {field: metrics.get(prefix + field) for field in LOGGED}
    row["episodes"] = int(row["episodes"])
    return row


def result_figures(result: Mapping[str, Any]) -> dict[str, Any]:
    """An ``evaluate_policy`` result (or the JSON of ``workbench evaluate --json``) as a row's
    figures."""
    low, high = result["interval_95"]
    phases = result["phases"] or {}
    return {
        "success": result["success_rate"],
        "success_low": low,
        "success_high": high,
        "episodes": result["episodes"],
        **{phase: phases.get(phase) for phase in PHASES},
    }


def start_row(
    figures: Mapping[str, Any], tags: Mapping[str, str], start: str, identity: str
) -> dict[str, Any]:
    """One row of ``success_by_start`` from a result's figures (``result_figures``) for the
    run with these tags."""
    return {
        "task": tags["task"],
        "method": method_label(dict(tags)),
        "seed": int(tags["seed"]),
        "start": start,
        **{field: figures[field] for field in LOGGED},
        "identity": identity,
    }

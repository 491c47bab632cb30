"""Test success of a profile's finished task runs split by where an episode starts: with the
object on the table, or already in the gripper (``in_hand_probability`` 0 and 1).

A run's logged test success mixes the two starts on Pick and Move (half of each) and the
paper's claim is about the first: a policy that solves every in-hand start and no table start
scores 0.5. ``workbench report PROFILE --by-start N`` evaluates each final policy on N
training-variant episodes from each start and adds the table to the report: the same N starts
for every policy of a task, a list of env seeds drawn from ``--starts-seed`` (0 unless told;
``evaluate_policy``'s ``starts_seed``), whatever the policy or its number of envs.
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

STARTS = {"from the table": 0.0, "in hand": 1.0}
"""Each start's ``in_hand_probability``."""
PHASES = ("reached", "held", "lifted")
"""The episode phases (``evaluate``'s ``phases``) kept beside each success rate."""


def splits_starts(env_id: str) -> bool:
    """Whether the task starts some episodes with the object in hand (Pick and Move, Put A
    inside B, Stack A on B)."""
    try:
        check_env_kwargs(env_id, {"in_hand_probability": 0.0})
    except ValueError:
        return False
    return True


def success_by_start(
    home: Home,
    runs: Mapping[str, tuple[str, dict[str, str]]],
    episodes: int,
    seed: int = 0,
    progress: Callable[[str], None] = lambda line: None,
) -> pd.DataFrame:
    """One row per (finished task run on a task with in-hand starts, start), for ``runs`` by
    stage identity (``cached_task_runs``): its success rate on ``episodes`` fresh episodes,
    the 95 % Wilson interval, and the fractions of episodes that reached, held and lifted the
    object."""
    rows = []
    for identity, (_, tags) in runs.items():
        if not splits_starts(tags["task"]):
            continue
        for start, probability in STARTS.items():
            result = evaluate_policy(
                home.stages / identity / POLICY_FILE,
                episodes,
                seed,
                "train",
                {"in_hand_probability": probability},
                starts_seed=seed,
            )
            rows.append(start_row(result, tags, start, identity))
            progress(
                f"{tags['task']} {rows[-1]['method']} seed {tags['seed']} {start}: "
                f"{result['success_rate']:.3f}"
            )
    return pd.DataFrame(rows)


def start_row(
    result: Mapping[str, Any], tags: Mapping[str, str], start: str, identity: str
) -> dict[str, Any]:
    """One row of ``success_by_start`` from an ``evaluate_policy`` result (or the JSON of
    ``workbench evaluate --json``) of the run with these tags."""
    low, high = result["interval_95"]
    phases = result["phases"] or {}
    return {
        "task": tags["task"],
        "method": method_label(dict(tags)),
        "seed": int(tags["seed"]),
        "start": start,
        "success": result["success_rate"],
        "success_low": low,
        "success_high": high,
        **{phase: phases.get(phase) for phase in PHASES},
        "episodes": result["episodes"],
        "identity": identity,
    }

"""Golden runs: each registered method's tiny seeded task run, its logged metrics and final
actor weights against the values stored in ``tests/data/golden/``. They pin the learners'
behaviour through refactors of the layers around them: a change to any value is its own
commit, with the reason, and writes the files again with ``WORKBENCH_WRITE_GOLDEN=1 pytest
tests/test_golden.py``.

Compared to rounding (relative 1e-4): BLAS kernels differ between CPUs (AVX2, AVX-512, AMX)
in the last bits, and a few updates carry those bits along; a behaviour change moves values
by far more."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.conftest import tiny_library
from workbench.methods import METHODS, train
from workbench.rl.config import NetworkConfig, TrainConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.run_config import TaskRunConfig

GOLDEN = Path(__file__).parent / "data" / "golden"
WRITE = os.environ.get("WORKBENCH_WRITE_GOLDEN") == "1"
RELATIVE = 1e-4
ABSOLUTE = 1e-6


def is_clock(key: str) -> bool:
    """A clock reading, which no two runs share (``time/...``, ``..._s``, ``..._ms``,
    ``..._s_per_episode``)."""
    return bool(re.search(r"^time/|_m?s(_|$)", key))


def golden_run(method: str) -> TaskRunConfig:
    """Two epochs of four episodes of 20 steps and 40 updates, small networks: every method
    updates its networks in both epochs (PAS owes 40 updates over 80 env steps, 0.5 for each
    of its 5 decisions an epoch)."""
    budget = TrainConfig(
        epochs=2,
        episodes_per_epoch=4,
        cycles=1,
        updates_per_cycle=40,
        eval_episodes=2,
        episode_length=20,
        network=NetworkConfig(hidden=[16, 16]),
    )
    return TaskRunConfig(env="workbench/PickAndMove-v0", method=method, seed=3, train=budget)


def unclocked(metrics: dict[str, float]) -> dict[str, float]:
    """``metrics`` without clock readings, as JSON keeps them."""
    return {key: float(value) for key, value in sorted(metrics.items()) if not is_clock(key)}


def logged(ctx: InMemoryContext, summary: dict[str, float]) -> dict[str, dict[str, float]]:
    """The metrics of each step and the run's summary (``final``)."""
    steps = {str(step): unclocked(metrics) for step, metrics in sorted(ctx.metrics.items())}
    return {**steps, "final": unclocked(summary)}


def actor_weights(state: dict) -> dict[str, np.ndarray]:
    return {
        f"{network}.{name}": tensor.detach().numpy()
        for network, weights in state.items()
        if network == "actor"
        for name, tensor in weights.items()
    }


@pytest.mark.parametrize("method", sorted(METHODS))
def test_a_methods_tiny_seeded_run_logs_and_learns_its_golden_values(method):
    ctx = InMemoryContext()
    skills = tiny_library() if METHODS[method].uses_skills else None
    torch.manual_seed(0)
    trained = train(golden_run(method), ctx, skills)
    metrics = logged(ctx, trained.summary)
    weights = actor_weights(trained.agent.state_dict())
    assert weights, "the agent has an actor"
    metrics_file, weights_file = GOLDEN / f"{method}.json", GOLDEN / f"{method}.npz"
    if WRITE:
        GOLDEN.mkdir(parents=True, exist_ok=True)
        metrics_file.write_text(json.dumps(metrics, indent=1, sort_keys=True) + "\n")
        np.savez(weights_file, **weights)
    stored = json.loads(metrics_file.read_text())
    assert sorted(metrics) == sorted(stored), "the steps logged"
    for step, values in stored.items():
        assert sorted(metrics[step]) == sorted(values), f"the keys logged at step {step}"
        for key, value in values.items():
            assert metrics[step][key] == pytest.approx(
                value, rel=RELATIVE, abs=ABSOLUTE, nan_ok=True
            ), f"{key} at step {step}"
    with np.load(weights_file) as golden:
        assert sorted(golden.files) == sorted(weights)
        for name in golden.files:
            np.testing.assert_allclose(
                weights[name], golden[name], rtol=RELATIVE, atol=ABSOLUTE, err_msg=name
            )

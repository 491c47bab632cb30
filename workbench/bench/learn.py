"""Test success per epoch of DDPG + HER on one env, for comparison with published curves, and
of PAS / HER-PAS over oracle skills."""

from __future__ import annotations

from collections.abc import Callable

from workbench.machine import one_torch_thread
from workbench.methods import train
from workbench.rl.memory_context import InMemoryContext
from workbench.run_config import TaskRunConfig
from workbench.skills.scripted import scripted_library


def bench_learn(
    run: TaskRunConfig, on_epoch: Callable[[int, dict[str, float]], None]
) -> dict[str, float]:
    """Train without caching or tracking; ``on_epoch(epoch, metrics)`` after every epoch."""
    with one_torch_thread():
        return train(run, InMemoryContext(on_epoch)).summary


def bench_pas(
    run: TaskRunConfig, on_epoch: Callable[[int, dict[str, float]], None]
) -> dict[str, float]:
    """PAS or HER-PAS (``run.method``) over the oracle skills, as ``bench_learn``."""
    with one_torch_thread():
        return train(run, InMemoryContext(on_epoch), scripted_library()).summary

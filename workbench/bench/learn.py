"""Test success per epoch of DDPG + HER on one env, for comparison with published curves."""

from __future__ import annotations

from collections.abc import Callable

from workbench.bench.machine import one_torch_thread
from workbench.pipeline.profile import TaskRunConfig
from workbench.rl.memory_context import InMemoryContext
from workbench.rl.trainer import train


def bench_learn(
    run: TaskRunConfig, on_epoch: Callable[[int, dict[str, float]], None]
) -> dict[str, float]:
    """Train without caching or tracking; ``on_epoch(epoch, metrics)`` after every epoch."""
    with one_torch_thread():
        return train(run, InMemoryContext(on_epoch))

"""A run context that keeps metrics and the last checkpoint in memory: for benchmarks, notebooks
and tests, where a training run needs no pipeline stage around it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any


class InMemoryContext:
    def __init__(self, on_epoch: Callable[[int, dict[str, float]], None] | None = None) -> None:
        self.metrics: dict[int, dict[str, float]] = {}
        self.checkpoint: dict[str, Any] | None = None
        self.arrays: dict[str, dict[str, Any]] = {}
        self.params: dict[str, Any] = {}
        self.artifacts: dict[str, bytes] = {}
        self.on_epoch = on_epoch

    def log_metrics(self, metrics: dict[str, float], step: int) -> None:
        self.metrics[step] = dict(metrics)
        if self.on_epoch is not None:
            self.on_epoch(step, dict(metrics))

    def log_params(self, params: dict[str, Any]) -> None:
        self.params.update(params)

    def progress(self, **fields: Any) -> None:
        pass

    def save_checkpoint(self, state: dict[str, Any]) -> None:
        self.checkpoint = dict(state)

    def load_checkpoint(self) -> dict[str, Any] | None:
        return self.checkpoint

    def save_arrays(self, name: str, arrays: dict[str, Any]) -> None:
        self.arrays[name] = arrays

    def log_artifact(self, path: Path, folder: str) -> None:
        self.artifacts[f"{folder}/{path.name}"] = path.read_bytes()

"""A stage: a function of (config, input artifacts) -> output artifacts, and what it may use.

A stage function is a top-level (importable) function ``fn(ctx: StageContext) -> dict | None``.
It reads ``ctx.config`` and the output folders of the stages it needs (``ctx.inputs``), writes its
own results under ``ctx.output``, and returns summary metrics. If it saves checkpoints with
``ctx.save_checkpoint``, an interrupted run resumes from the last one (``ctx.load_checkpoint``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel

from workbench.errors import WorkbenchInputError
from workbench.files import atomic_path
from workbench.pipeline.identity import identity_values, stage_identity

if TYPE_CHECKING:
    from multiprocessing.queues import Queue
    from multiprocessing.synchronize import Event

    from workbench.tracking import Tracker

StageFunction = Callable[["StageContext"], Mapping[str, float] | None]
CHECKPOINT_FILE = "state.pt"


class StageStopped(KeyboardInterrupt):
    """The pipeline asked its running stages to stop (a pruned Optuna trial): raised at the
    stage's next logged step, before that step is logged, so a resume repeats no step. A
    KeyboardInterrupt, so that no ``except Exception`` in a stage swallows it."""


def stage_label(name: str) -> str:
    """``train/workbench/PickAndMove-v0/herlase-K1/seed0`` -> ``herlase-K1 s0 PickAndMove``
    (a task run's MLflow run name: what differs between the runs of one experiment first, where
    a narrow column still shows it); other stage names as they are."""
    parts = name.split("/")
    if parts[0] != "train" or len(parts) < 4 or not parts[-1].startswith("seed"):
        return name
    env = parts[-3].removesuffix("-v0").removesuffix("-v4")
    return f"{parts[-2]} s{parts[-1].removeprefix('seed')} {env}"


@dataclass(frozen=True)
class Stage:
    """One node of the pipeline graph.

    ``kind`` names what the stage computes (``task.train``), stably across refactors;
    ``schema`` is that kind's version: bump it when a new default or a change of the stage's
    code must invalidate results cached under the old one (``workbench.pipeline.identity``).
    """

    name: str
    run: StageFunction
    config: BaseModel
    needs: tuple[str, ...] = ()
    tags: Mapping[str, str] = field(default_factory=dict)
    kind: str = field(kw_only=True)
    schema: int = field(default=1, kw_only=True)

    @property
    def label(self) -> str:
        """The short name the terminal and MLflow's runs table show."""
        return stage_label(self.name)

    def config_dict(self) -> dict[str, Any]:
        return self.config.model_dump(mode="json")

    def identity(self, input_identities: Mapping[str, str]) -> str:
        """Hash of what determines the result: kind, schema, config and inputs."""
        return stage_identity(
            self.kind, self.schema, identity_values(self.config), input_identities
        )


@dataclass
class StageContext:
    """What a running stage sees. Created by the worker; stages never build one."""

    name: str
    config: Any
    inputs: dict[str, Path]
    output: Path
    checkpoint_dir: Path
    run_id: str
    tracker: Tracker
    events: Queue[dict[str, Any]] | None = None
    stop: Event | None = None
    on_checkpoint: Callable[[Path, str], None] | None = None
    _last_steps: dict[str, int] = field(default_factory=dict, init=False, repr=False)

    def log_metrics(self, metrics: Mapping[str, float], step: int) -> None:
        """Log one step's metrics (one batched request) and show them in the live progress;
        raises :class:`StageStopped` instead when the pipeline asked its stages to stop.

        Idempotent per (key, step): a stage resumed from a checkpoint taken before its last
        logged step (a kill between logging an epoch and checkpointing it) repeats that step
        exactly, and its metrics are not logged a second time."""
        if self.stop is not None and self.stop.is_set():
            raise StageStopped(self.name)
        self.log_new_metrics(metrics, step)
        self.progress(step=step, **{k: float(v) for k, v in metrics.items()})

    def log_new_metrics(self, metrics: Mapping[str, float], step: int) -> None:
        """Log those of ``metrics`` that the run holds at no step from ``step`` on."""
        new = {key: value for key, value in metrics.items() if step > self._last_step(key)}
        if new:
            self.tracker.log_metrics(self.run_id, new, step)
            self._last_steps.update(dict.fromkeys(new, step))

    def _last_step(self, key: str) -> int:
        if key not in self._last_steps:
            history = self.tracker.metric_history(self.run_id, key)
            self._last_steps[key] = max((s for s, _ in history), default=-1)
        return self._last_steps[key]

    def log_params(self, params: Mapping[str, Any]) -> None:
        """Parameters of the stage's run beyond its config (flattened, as MLflow params)."""
        self.tracker.log_params(self.run_id, params)

    def progress(self, **fields: Any) -> None:
        """Send progress fields (``epoch``, ``epochs``, ``success``, ...) to the pipeline's
        display; free to call often."""
        if self.events is not None:
            self.events.put({"stage": self.name, "event": "progress", **fields})

    def save_checkpoint(self, state: Mapping[str, Any]) -> None:
        """Atomically replace the stage's checkpoint (tensors, numbers, strings, lists, dicts)."""
        import torch

        with atomic_path(self.checkpoint_dir / CHECKPOINT_FILE) as temporary:
            torch.save(dict(state), temporary)
        if self.on_checkpoint is not None:
            self.on_checkpoint(self.checkpoint_dir / CHECKPOINT_FILE, self.run_id)

    def save_arrays(self, name: str, arrays: Mapping[str, Any]) -> None:
        """Write numpy arrays as ``name`` (an .npz path under the stage's output), atomically;
        they become artifacts of the stage's run."""
        import numpy as np

        path = self.output / name
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as temporary, open(temporary, "wb") as handle:
            np.savez_compressed(handle, **arrays)

    def log_artifact(self, path: Path, folder: str) -> None:
        """Log a file to the stage's MLflow run now, under ``folder`` of its artifacts and by
        its own name, outside the stage's output: a run's videos, say."""
        self.tracker.log_artifact(self.run_id, path, folder)

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The last saved checkpoint, or None on a fresh start. Loaded without pickle."""
        import torch

        path = self.checkpoint_dir / CHECKPOINT_FILE
        if not path.exists():
            return None
        try:
            if not path.is_file():
                raise IsADirectoryError(path)
            return torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:
            raise WorkbenchInputError(
                f"checkpoint '{path}' cannot be read ({type(error).__name__}); "
                "delete it to restart the stage from scratch"
            ) from None

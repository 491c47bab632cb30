"""What the dashboard may show: the task runs MLflow holds and their rollout records.

Everything the browser names (an experiment, a run id, a rollout file) is checked here against
what the store lists, and every file read is resolved inside the home. A run whose artifacts
are not in the home (a tracking server's store) is downloaded into ``HOME/dashboard/`` first.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse
from urllib.request import url2pathname

import numpy as np
import pandas as pd

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.report.curves import success_curves
from workbench.rl.rollouts import ROLLOUT_NAME, rollout_epochs, rollout_name, trees_of
from workbench.search.tree import SearchTree
from workbench.tracking import STAGE_TAG, Tracker

ROLLOUTS = "output/rollouts"


def resolve_in_home(home: Home, path: str | Path) -> Path:
    """``path`` (relative to the home, or absolute) with links and ``..`` resolved; refused
    unless it lies inside the home."""
    root = home.root.resolve()
    resolved = (root / path).resolve()
    if not resolved.is_relative_to(root):
        raise WorkbenchInputError(f"'{path}' is outside the home {root}; refused")
    return resolved


@dataclass(frozen=True)
class TaskRun:
    """A task-training run; ``run_id`` is the run that holds its metrics and artifacts (the
    producing run when the stage was reused)."""

    run_id: str
    task: str
    method: str
    seed: int


@dataclass(frozen=True)
class Rollout:
    """One recorded episode: ``poses[t]`` is the state before action ``t`` (``T + 1`` of them,
    ``[nbody, 7]`` each: position, quaternion wxyz); ``labels[t]`` says what chose action
    ``t`` (``policy`` or a skill); ``trees`` are (planning step, tree) pairs in step order."""

    goal: np.ndarray
    actions: np.ndarray
    success: np.ndarray
    labels: np.ndarray
    poses: np.ndarray | None
    trees: list[tuple[int, SearchTree]]

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def reward(self) -> np.ndarray:
        """Per-step reward: 0 on success, -1 otherwise (every task of the suite)."""
        return self.success - 1.0

    def tree_at(self, step: int) -> int | None:
        """Index of the latest tree planned at or before ``step``, if any."""
        planned = [index for index, (at, _) in enumerate(self.trees) if at <= step]
        return planned[-1] if planned else None


def load_rollout(path: Path) -> Rollout:
    with np.load(path, allow_pickle=False) as npz:
        arrays = dict(npz)
    trees = [(step, SearchTree.from_arrays(fields)) for step, fields in trees_of(arrays)]
    return Rollout(
        goal=arrays["goal"],
        actions=arrays["actions"],
        success=arrays["success"],
        labels=arrays["labels"].astype(str),
        poses=arrays.get("poses"),
        trees=trees,
    )


class RunCatalog:
    """The task runs and rollouts of one home's MLflow store, read on demand."""

    def __init__(self, home: Home, tracker: Tracker | None = None) -> None:
        self.home = home
        self.tracker = tracker or Tracker(home.tracking_uri, home.artifact_root)
        self._runs: dict[str, TaskRun] = {}

    def experiments(self) -> list[str]:
        """Experiments holding at least one finished task run."""
        return [
            name
            for name in self.tracker.experiment_names()
            if any(
                run.data.tags[STAGE_TAG].startswith("train/")
                for run in self.tracker.finished_runs(name, STAGE_TAG)
            )
        ]

    def curves(self, experiment: str) -> pd.DataFrame:
        """The experiment's success curves (``report.curves``); its runs become known."""
        if experiment not in self.experiments():
            raise WorkbenchInputError(f"unknown experiment '{experiment}'")
        curves = success_curves(self.tracker, experiment)
        for row in curves.drop_duplicates("run_id").itertuples():
            self._runs[row.run_id] = TaskRun(row.run_id, row.task, row.method, int(row.seed))
        return curves

    def run(self, run_id: str) -> TaskRun:
        if run_id not in self._runs:
            raise WorkbenchInputError(f"unknown run id '{run_id}': not a task run listed here")
        return self._runs[run_id]

    def rollouts(self, run_id: str) -> list[str]:
        """The run's rollout file names (``epochNNNN_train.npz``, ``_test.npz``), sorted."""
        self.run(run_id)
        names = (Path(p).name for p in self.tracker.list_artifacts(run_id, ROLLOUTS))
        return sorted(name for name in names if ROLLOUT_NAME.fullmatch(name))

    def epochs(self, run_id: str) -> list[int]:
        """The epochs (counted from 1) with rollouts recorded."""
        return sorted(rollout_epochs(self.rollouts(run_id)))

    def epoch_rollout(self, run_id: str, epoch: int, kind: str) -> str:
        """The name of epoch ``epoch``'s ``kind`` (train, test) rollout file."""
        numbers = rollout_epochs(self.rollouts(run_id))
        if epoch not in numbers:
            raise WorkbenchInputError(
                f"run {run_id} has no rollout of epoch {epoch} (recorded: "
                f"{', '.join(map(str, sorted(numbers))) or 'none'})"
            )
        return rollout_name(numbers[epoch], kind)

    def rollout_path(self, run_id: str, name: str) -> Path:
        """The local file of a listed rollout, inside the home."""
        if name not in self.rollouts(run_id):
            raise WorkbenchInputError(f"run {run_id} has no rollout '{name}'")
        artifact = f"{ROLLOUTS}/{name}"
        uri = urlparse(self.tracker.artifact_uri(run_id))
        if uri.scheme in ("", "file"):
            stored = Path(url2pathname(uri.path)) / artifact
            if stored.resolve().is_relative_to(self.home.root.resolve()):
                return resolve_in_home(self.home, stored)
        cache = resolve_in_home(self.home, Path("dashboard") / run_id)
        return resolve_in_home(self.home, self.tracker.download_artifact(run_id, artifact, cache))

    def load(self, run_id: str, name: str) -> Rollout:
        return load_rollout(self.rollout_path(run_id, name))

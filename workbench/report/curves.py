"""Test-success curves of a profile's task runs, read from MLflow, and their summaries. Beside
test success each point carries the epoch's training success (the exploration's) and, for
HERLASE runs, the executed skill calls' object error against T's prediction (NaN where a run
logs none).

A reused stage adds no run; a profile's report also reads the runs that produced its cached
stages (``cached``). Homes of earlier versions hold reuse records that name the run they
reused (``workbench.reused_from``); curves are read from that run. Runs with the same stage
identity are one curve; a run of the same cell (task, line, seed) as a cached stage under
another identity (an earlier profile or code of the experiment) is superseded by it. Given the
profile's own task runs (``current``), a run of one of its cells under none of their
identities is left out whether or not its cell ran again, and listed: a report never mixes
runs of two configs under one line.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
import pandas as pd

from workbench.report.statistics import aggregates_with_intervals, curve_band, seed_values
from workbench.run_config import method_label
from workbench.tracking import HASH_TAG, REUSED_FROM_TAG, STAGE_TAG, Tracker

SUCCESS = "test/success_rate"
PER_EPOCH = {
    "env_steps": "env_steps",
    "train_success": "train/success_rate",
    "model_error_m": "explore/model_error_object_m",
}
"""Curve column -> the metric it is read from, beside ``success``."""
THRESHOLDS = (0.5, 0.8)
LAST_EPOCHS = 3
"""The last epochs whose mean success is a run's ``last3`` (steadier than its last epoch)."""
SUMMARISED = ("final", "last3", "auc", *(f"epochs_to_{t}" for t in THRESHOLDS))
LEFT_OUT_COLUMNS = ["task", "method", "seed", "identity", "run_id"]
"""A run ``report_runs`` leaves out: its cell, stage identity and MLflow run."""


def success_curves(
    tracker: Tracker,
    experiment: str,
    cached: dict[str, tuple[str, dict[str, str]]] | None = None,
) -> pd.DataFrame:
    """One row per (run, epoch) of every finished task run of ``experiment``, and of the
    ``cached`` runs (stage identity -> producing run id and tags: stages this experiment's
    pipelines reused from elsewhere): task, method (with its skill set), seed, epoch, success."""
    runs, _ = report_runs(tracker, experiment, cached)
    return run_curves(tracker, list(runs.values()))


def report_runs(
    tracker: Tracker,
    experiment: str,
    cached: dict[str, tuple[str, dict[str, str]]] | None = None,
    current: Mapping[str, Mapping[str, str]] | None = None,
) -> tuple[dict[str, tuple[str, dict[str, str]]], pd.DataFrame]:
    """The task runs a report draws, by stage identity (run id and tags): the ``cached`` ones
    and every finished task run of ``experiment`` that no cached stage of its cell
    supersedes; with ``current`` (the profile's task runs: identity -> tags), only those of
    its cells, each under its identity. Second, the runs of its cells under another
    identity, left out (``LEFT_OUT_COLUMNS``)."""
    runs: dict[str, tuple[str, dict[str, str]]] = dict(cached or {})
    cells = {_cell(tags) for _, tags in runs.values()}
    profile_cells = {_cell(tags) for tags in (current or {}).values()}
    left_out = []
    for run in tracker.finished_runs(experiment, STAGE_TAG):
        tags = run.data.tags
        identity = tags.get(HASH_TAG, run.info.run_id)
        if not tags[STAGE_TAG].startswith("train/") or identity in runs:
            continue
        cell = _cell(tags)
        if current is not None and identity not in current:
            if cell in profile_cells:  # another config of one of its cells
                task, method, seed = cell
                left_out.append([task, method, int(seed), identity, run.info.run_id])
            continue
        if cell in cells:
            continue  # superseded: the cached stage of its cell is another identity
        runs[identity] = (tags.get(REUSED_FROM_TAG) or run.info.run_id, tags)
    return runs, pd.DataFrame(left_out, columns=LEFT_OUT_COLUMNS)


def _cell(tags: Mapping[str, str]) -> tuple[str, str, str]:
    """A task run's cell: its task, line (``method_label``) and seed."""
    return tags["task"], method_label(tags), str(tags["seed"])


def epoch_histories(
    tracker: Tracker, run_id: str, metrics: Iterable[str] = ()
) -> dict[str, dict[int, float]]:
    """A task run's test success and each of ``metrics``, by epoch counted from 1. Runs made
    before epochs were counted from 1 everywhere (CHANGELOG, 2026-12-22) logged their first
    epoch at step 0: their steps shift by one. A step logged twice (a run killed between
    logging an epoch and checkpointing it logs that epoch again when it resumes, the same
    value: resumption is exact) keeps its last value."""
    histories = {key: tracker.metric_history(run_id, key) for key in (SUCCESS, *metrics)}
    shift = 1 if any(step == 0 for step, _ in histories[SUCCESS]) else 0
    return {key: {step + shift: v for step, v in history} for key, history in histories.items()}


def run_curves(tracker: Tracker, runs: list[tuple[str, dict[str, str]]]) -> pd.DataFrame:
    """The curves of the given (run id, tags with task, method, seed, skill_set) pairs."""
    rows = []
    for run_id, tags in runs:
        by_epoch = epoch_histories(tracker, run_id, PER_EPOCH.values())
        rows += [
            {
                "task": tags["task"],
                "method": method_label(tags),
                "seed": int(tags["seed"]),
                "epoch": epoch,
                "success": value,
                **{c: by_epoch[m].get(epoch, float("nan")) for c, m in PER_EPOCH.items()},
                "run_id": run_id,
            }
            for epoch, value in by_epoch[SUCCESS].items()
        ]
    columns = ["task", "method", "seed", "epoch", "success", *PER_EPOCH, "run_id"]
    return pd.DataFrame(rows, columns=columns).sort_values(["task", "method", "seed", "epoch"])


def mean_band(curves: pd.DataFrame, column: str = "success") -> pd.DataFrame:
    """Per epoch of one method's curves: the mean of ``column`` over its runs (one per seed)
    and its 95 % stratified bootstrap interval, NaN under ``MIN_SEEDS`` seeds (columns epoch,
    mean, low, high). The runs are taken in the order of their seeds: by their MLflow run ids,
    which every home that imports them draws anew, the bootstrap's band moved from home to
    home."""
    table = curves.pivot(index="epoch", columns="seed", values=column)
    mean, low, high = curve_band(table.to_numpy(dtype=float).T)
    return pd.DataFrame({"epoch": table.index.to_numpy(), "mean": mean, "low": low, "high": high})


def per_seed_summary(curves: pd.DataFrame) -> pd.DataFrame:
    """Per run: final success, the mean of its last ``LAST_EPOCHS`` epochs, epochs to each
    threshold (NaN when never reached), and the area under the curve (mean success over
    epochs)."""

    def summarize(run: pd.DataFrame) -> pd.Series:
        run = run.sort_values("epoch")
        out = {"epochs": int(run["epoch"].max()), "final": run["success"].iloc[-1]}
        out["last3"] = run["success"].iloc[-LAST_EPOCHS:].mean()
        for threshold in THRESHOLDS:
            reached = run.loc[run["success"] >= threshold, "epoch"]
            out[f"epochs_to_{threshold}"] = float(reached.min()) if len(reached) else np.nan
        out["auc"] = run["success"].mean()
        return pd.Series(out)

    keys = ["task", "method", "seed"]
    return curves.groupby(keys).apply(summarize, include_groups=False).reset_index()


def summary_table(curves: pd.DataFrame) -> pd.DataFrame:
    """Per (task, method): seeds and, per per-seed figure (``SUMMARISED``), its mean and IQM
    with their 95 % stratified bootstrap intervals (``final``, ``final_low``, ``final_high``,
    ``final_iqm``, ...; no interval under ``MIN_SEEDS``) and each seed's value
    (``final_per_seed``); epochs-to-threshold figures are over the seeds that reached it
    (``reached``)."""
    runs = per_seed_summary(curves)
    rows = []
    for (task, method), group in runs.groupby(["task", "method"]):
        row: dict[str, object] = {"task": task, "method": method, "seeds": len(group)}
        for column in SUMMARISED:
            values = group.sort_values("seed")[column].to_numpy(dtype=float)
            estimates = aggregates_with_intervals(values)
            row[column] = estimates["mean"]
            row[f"{column}_low"], row[f"{column}_high"] = (
                estimates["mean_low"],
                estimates["mean_high"],
            )
            for end in ("", "_low", "_high"):
                row[f"{column}_iqm{end}"] = estimates[f"iqm{end}"]
            row[f"{column}_per_seed"] = seed_values(values)
            if column.startswith("epochs_to"):
                row[f"{column}_reached"] = int((~np.isnan(values)).sum())
        rows.append(row)
    return pd.DataFrame(rows)

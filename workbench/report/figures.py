"""The paper's "success plot": test success (%) against epochs, one panel per task, one line
per method, the mean over seeds over each seed's own thin line, with a 95 % stratified
bootstrap band from three seeds on, each panel's legend giving its seeds per method; drawn
the same way for any other per-epoch column of the curves (the look-ahead's model error)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt
import pandas as pd
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from workbench.methods import METHODS
from workbench.report.curves import mean_band
from workbench.report.statistics import MIN_SEEDS
from workbench.run_config import split_method_label


def method_name(label: str) -> str:
    """A figure's name of a method label (``herlase-K1`` -> ``HERLASE (K1)``); a variant's
    label (``her-grip-policy``) is its name."""
    base, skill_set = split_method_label(label)
    name = METHODS[base].label if base in METHODS else base
    return f"{name} ({skill_set})" if skill_set else name


def method_colours(methods: list[str]) -> dict[str, str]:
    """One colour (hex) per method, in sorted order along matplotlib's default cycle: the same
    method keeps its colour across panels, figures and the dashboard's chart."""
    cycle = [to_hex(c) for c in plt.rcParams["axes.prop_cycle"].by_key()["color"]]
    return {method: cycle[i % len(cycle)] for i, method in enumerate(sorted(methods))}


@dataclass(frozen=True)
class Axis:
    """What a figure's y axis shows: a curves column, its label, the factor a value is drawn
    at (100 for a rate in %), and fixed limits (None: matplotlib's)."""

    column: str
    label: str
    scale: float
    limits: tuple[float, float] | None = None


SUCCESS_AXIS = Axis("success", "test success (%)", 100.0, (-2, 102))
MODEL_ERROR_AXIS = Axis("model_error_m", "executed calls' object error\nagainst T (cm)", 100.0)


def curve_figure(curves: pd.DataFrame, stem: Path, y: Axis = SUCCESS_AXIS) -> list[Path]:
    """Writes ``stem``.png, ``stem``.svg (its text as text) and ``stem``.pdf; returns their
    paths, the PNG first. The same curves give the same bytes in each format: no creation
    date, a fixed salt for the SVG's ids."""
    figure = draw_curves(curves, y)
    undated = {".png": {}, ".svg": {"Date": None}, ".pdf": {"CreationDate": None}}
    paths = [stem.with_suffix(suffix) for suffix in undated]
    with plt.rc_context({"svg.fonttype": "none", "pdf.fonttype": 42, "svg.hashsalt": "workbench"}):
        for path in paths:
            figure.savefig(path, dpi=120, metadata=undated[path.suffix])
    plt.close(figure)
    return paths


def draw_curves(curves: pd.DataFrame, y: Axis = SUCCESS_AXIS) -> Figure:
    """The figure: a panel per task, its legend under it giving each method's seeds on that
    task. Where the curves hold env steps, each panel has an env-steps axis on top (the
    median steps per epoch of its runs). Constrained layout keeps every legend inside."""
    steps_per_epoch = (
        (curves["env_steps"] / curves["epoch"]).groupby(curves["task"]).median().dropna()
        if "env_steps" in curves
        else pd.Series(dtype=float)
    )
    tasks = sorted(curves["task"].unique())
    colours = method_colours(sorted(curves["method"].unique()))
    figure, axes = plt.subplots(
        1,
        len(tasks),
        figsize=(4.2 * len(tasks), 4.2),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for axis, task in zip(axes[0], tasks, strict=True):
        panel = curves[curves["task"] == task]
        for method, group in panel.groupby("method"):
            for _, run in group.groupby("seed"):  # each seed thinly under the mean, in order
                axis.plot(
                    run["epoch"], y.scale * run[y.column], color=colours[method], lw=0.7, alpha=0.35
                )
            band = mean_band(group, y.column)
            seeds = group["seed"].nunique()
            axis.plot(
                band["epoch"],
                y.scale * band["mean"],
                color=colours[method],
                label=f"{method_name(str(method))}, n = {seeds}",
            )
            axis.fill_between(
                band["epoch"],
                y.scale * band["low"],
                y.scale * band["high"],
                alpha=0.2,
                color=colours[method],
            )
        axis.set_title(task.removeprefix("workbench/"))
        axis.set_xlabel("epoch")
        axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        if y.limits is not None:
            axis.set_ylim(*y.limits)
        axis.grid(alpha=0.3)
        axis.legend(
            loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, fontsize="small", frameon=False
        )
        steps = steps_per_epoch.get(task)
        if steps:
            scale = steps / 1000
            top = axis.secondary_xaxis(
                "top", functions=(lambda e, s=scale: e * s, lambda k, s=scale: k / s)
            )
            top.set_xlabel("env steps (thousands)", fontsize="small")
    axes[0][0].set_ylabel(y.label)
    figure.suptitle(
        "mean over seeds (thin: each seed); band: 95 % stratified bootstrap over the seeds, "
        f"drawn where n >= {MIN_SEEDS}",
        fontsize="small",
    )
    return figure

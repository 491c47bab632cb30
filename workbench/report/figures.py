"""The paper's "success plot": test success (%) against epochs, one panel per task, one line
per method, the mean over seeds over each seed's own thin line, with a 95 % stratified
bootstrap band from three seeds on, each panel's legend giving its seeds per method; drawn
the same way for any other per-epoch column of the curves (the look-ahead's model error)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.colors import to_hex, to_rgb
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from workbench.methods import METHODS
from workbench.report.curves import mean_band
from workbench.report.statistics import MIN_SEEDS
from workbench.run_config import SKILL_SETS, split_method_label

VARIANT_PHRASES = {"grip-policy": "policy's grip"}
"""How a figure names a variant's difference from its method, where the slug says it tersely
(``her-grip-policy`` -> ``HER (policy's grip)``); any other reads as its slug, spaced."""

PALETTE = [to_hex(plt.get_cmap("tab10")(i)) for i in range(10)]
"""The methods' colours, in the registry's order; a line without a registered method takes
the last (grey)."""
SKILL_SET_DASHES = ("-", ":", "-.")
"""A skill-based method's skill sets (``SKILL_SETS``' order): the first solid, as the paper's
lines are, the others dotted and dash-dotted, and lighter and darker."""
SKILL_SET_SHADES = (0.0, 0.45, -0.35)
VARIANT_DASHES = "--"


@dataclass(frozen=True)
class LineLook:
    """How a report line (``run_config.method_label``) is drawn, in every figure of every
    report and in the dashboard: its name, its colour (its method's, from the registry) and
    its dashes (its variant and skill set)."""

    name: str
    colour: str
    dashes: str
    order: tuple[int, int, str]
    """Where it stands in a legend: its method's place in the registry, its skill set's, its
    variant's name (none first)."""


def line_look(label: str) -> LineLook:
    """``herlase-K1`` -> HERLASE, solid purple; ``herlase-K2`` -> HERLASE (K2), dotted and
    lighter; ``her-grip-policy`` -> HER (policy's grip), dashed blue. A variant is a line of
    the method its name begins with (``pipelines/paper.yaml`` names them so)."""
    name, skill_set = split_method_label(label)
    base = name if name in METHODS else _method_prefix(name)
    variant = name.removeprefix(f"{base}-") if base is not None and base != name else None
    colour = PALETTE[list(METHODS).index(base)] if base is not None else PALETTE[7]
    shown = METHODS[base].label if base is not None else name
    if variant is not None:
        shown = f"{shown} ({VARIANT_PHRASES.get(variant, variant.replace('-', ' '))})"
    order = list(SKILL_SETS).index(skill_set) if skill_set in SKILL_SETS else 0
    if order:
        shown = f"{shown} ({skill_set})"
    dashes = VARIANT_DASHES if variant is not None else SKILL_SET_DASHES[order % 3]
    place = list(METHODS).index(base) if base is not None else len(METHODS)
    return LineLook(
        shown, _shade(colour, SKILL_SET_SHADES[order % 3]), dashes, (place, order, variant or "")
    )


def _method_prefix(name: str) -> str | None:
    """The longest registered method that ``name`` extends (``herlase-grip-policy`` ->
    ``herlase``, not ``her``)."""
    bases = [method for method in METHODS if name.startswith(f"{method}-")]
    return max(bases, key=len) if bases else None


def _shade(colour: str, towards: float) -> str:
    """``colour`` mixed towards white (``towards`` > 0) or black (< 0) by that fraction."""
    rgb = np.array(to_rgb(colour))
    target = 1.0 if towards > 0 else 0.0
    return to_hex(rgb + abs(towards) * (target - rgb))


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
    return save_figure(draw_curves(curves, y), stem)


def save_figure(figure: Figure, stem: Path) -> list[Path]:
    """``figure`` as ``stem``.png, .svg (its text as text) and .pdf, undated (no creation
    date, a fixed salt for the SVG's ids: the same figure gives the same bytes), then closed;
    their paths, the PNG first."""
    undated = {".png": {}, ".svg": {"Date": None}, ".pdf": {"CreationDate": None}}
    paths = [stem.with_suffix(suffix) for suffix in undated]
    with plt.rc_context({"svg.fonttype": "none", "pdf.fonttype": 42, "svg.hashsalt": "workbench"}):
        for path in paths:
            figure.savefig(path, dpi=120, metadata=undated[path.suffix])
    plt.close(figure)
    return paths


def draw_curves(curves: pd.DataFrame, y: Axis = SUCCESS_AXIS) -> Figure:
    """The figure: a panel per task, its title giving each line's seeds on that task, and one
    legend under the panels. Where the curves hold env steps, each panel has an env-steps axis
    on top (the median steps per epoch of its runs). Constrained layout keeps the legend
    inside."""
    steps_per_epoch = (
        (curves["env_steps"] / curves["epoch"]).groupby(curves["task"]).median().dropna()
        if "env_steps" in curves
        else pd.Series(dtype=float)
    )
    tasks = sorted(curves["task"].unique())
    looks = {str(label): line_look(str(label)) for label in curves["method"].unique()}
    figure, axes = plt.subplots(
        1,
        len(tasks),
        figsize=(4.2 * len(tasks), 4.6),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for axis, task in zip(axes[0], tasks, strict=True):
        panel = curves[curves["task"] == task]
        for method, group in panel.groupby("method"):
            look = looks[str(method)]
            for _, run in group.groupby("seed"):  # each seed thinly under the mean, in order
                axis.plot(
                    run["epoch"],
                    y.scale * run[y.column],
                    color=look.colour,
                    ls=look.dashes,
                    lw=0.7,
                    alpha=0.35,
                )
            band = mean_band(group, y.column)
            axis.plot(
                band["epoch"],
                y.scale * band["mean"],
                color=look.colour,
                ls=look.dashes,
                label=look.name,
            )
            axis.fill_between(
                band["epoch"],
                y.scale * band["low"],
                y.scale * band["high"],
                alpha=0.2,
                color=look.colour,
            )
        axis.set_title(
            f"{task.removeprefix('workbench/')}\n{panel_seeds(panel, looks)}", fontsize="medium"
        )
        axis.set_xlabel("epoch")
        axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        if y.limits is not None:
            axis.set_ylim(*y.limits)
        axis.grid(alpha=0.3)
        steps = steps_per_epoch.get(task)
        if steps:
            scale = steps / 1000
            top = axis.secondary_xaxis(
                "top", functions=(lambda e, s=scale: e * s, lambda k, s=scale: k / s)
            )
            top.set_xlabel("env steps (thousands)", fontsize="small")
    axes[0][0].set_ylabel(y.label)
    handles: dict[str, Any] = {}
    for axis in axes[0]:  # every line once, in the registry's order
        for handle, name in zip(*axis.get_legend_handles_labels(), strict=True):
            handles.setdefault(name, handle)
    order = {look.name: look.order for look in looks.values()}
    names = sorted(handles, key=order.__getitem__)
    figure.legend(
        [handles[n] for n in names],
        names,
        loc="outside lower center",
        ncol=min(len(names), 2 * len(tasks)),
        fontsize="small",
        frameon=False,
    )
    figure.suptitle(
        "mean over seeds (thin: each seed); band: 95 % stratified bootstrap over the seeds, "
        f"drawn where n >= {MIN_SEEDS}",
        fontsize="small",
    )
    return figure


def panel_seeds(panel: pd.DataFrame, looks: dict[str, LineLook]) -> str:
    """A panel's seeds per line: ``n = 3`` where every line has 3, else each line's."""
    seeds = panel.groupby("method")["seed"].nunique()
    if seeds.nunique() == 1:
        return f"n = {seeds.iloc[0]}"
    lines = sorted(seeds.index, key=lambda m: looks[str(m)].order)
    return "n: " + ", ".join(f"{looks[str(m)].name} {seeds[m]}" for m in lines)


def score_matrices(runs: pd.DataFrame, column: str) -> dict[str, np.ndarray]:
    """Per line of per-seed ``runs`` (task, method, seed, ``column``): its (seeds x tasks)
    matrix over every task of ``runs``, of the seeds it ran on each (in order); a line that
    missed a task, or has no seed common to all, is left out."""
    tasks = sorted(runs["task"].unique())
    matrices = {}
    for line, group in runs.groupby("method"):
        table = group.pivot_table(index="seed", columns="task", values=column)
        if list(table.columns) == tasks:
            full = table.dropna()
            if len(full):
                matrices[str(line)] = full.sort_index().to_numpy(dtype=float)
    return matrices


PROFILE_THRESHOLDS = np.linspace(0.0, 1.0, 41)


def draw_aggregates(runs: pd.DataFrame, column: str, leader: str) -> Figure | None:
    """rliable's aggregate view of per-seed ``runs`` over their tasks: each line's IQM over
    every run with its 95 % stratified bootstrap interval (the tasks as strata), the
    performance profiles (the fraction of runs above each success), and ``leader``'s
    probability of improvement over each other line, averaged over the tasks. None with fewer
    than two tasks or two lines that ran them all."""
    from rliable import plot_utils

    from workbench.report.statistics import across_tasks, improvement_across_tasks, run_profiles

    scores = score_matrices(runs, column)
    tasks = runs["task"].nunique()
    if tasks < 2 or len(scores) < 2:
        return None
    lines = sorted(scores, key=lambda line: line_look(line).order)
    looks = {line: line_look(line) for line in lines}
    figure, (iqm_axis, profile_axis, improvement_axis) = plt.subplots(
        1, 3, figsize=(15, 0.5 * len(lines) + 2.6), layout="constrained"
    )
    aggregates = across_tasks(scores)
    for row, line in enumerate(reversed(lines)):
        got = aggregates[line]
        iqm_axis.barh(
            row,
            got["iqm_high"] - got["iqm_low"],
            left=got["iqm_low"],
            height=0.6,
            color=looks[line].colour,
            alpha=0.75,
        )
        iqm_axis.vlines(got["iqm"], row - 0.3, row + 0.3, color="k")
    iqm_axis.set_yticks(range(len(lines)), [looks[line].name for line in reversed(lines)])
    iqm_axis.set_xlim(0, 1)
    iqm_axis.set_xlabel(f"IQM of {column} success (every seed of every task)")
    iqm_axis.grid(axis="x", alpha=0.3)
    profiles, bands = run_profiles(scores, PROFILE_THRESHOLDS)
    plot_utils.plot_performance_profiles(
        {looks[line].name: profiles[line] for line in lines},
        PROFILE_THRESHOLDS,
        performance_profile_cis={looks[line].name: bands[line] for line in lines},
        colors={looks[line].name: looks[line].colour for line in lines},
        linestyles={looks[line].name: looks[line].dashes for line in lines},
        ax=profile_axis,
        xlabel=r"success $\tau$",
        ylabel=r"fraction of runs with success $> \tau$",
        labelsize="medium",
        ticklabelsize="small",
    )
    others = [line for line in lines if line != leader]
    if leader in scores and others:
        pairs = {
            f"{looks[leader].name},{looks[o].name}": (scores[leader], scores[o]) for o in others
        }
        improvement = improvement_across_tasks(pairs)
        plot_utils.plot_probability_of_improvement(
            {pair: got["p_improvement"] for pair, got in improvement.items()},
            {
                pair: np.array([got["p_improvement_low"], got["p_improvement_high"]])
                for pair, got in improvement.items()
            },
            ax=improvement_axis,
            colors=[looks[o].colour for o in others],
            xlabel="P(X > Y), averaged over the tasks",
            left_ylabel="X",
            right_ylabel="Y",
            labelsize="medium",
            ticklabelsize="small",
        )
    else:
        improvement_axis.set_axis_off()
    seeds = sorted({len(matrix) for matrix in scores.values()})
    figure.suptitle(
        f"across {tasks} tasks, {'/'.join(map(str, seeds))} seeds a task; intervals: 95 % "
        "stratified bootstrap, the tasks as strata (below 5 seeds a task they cover less: "
        "docs/reproduction.md)",
        fontsize="small",
    )
    return figure

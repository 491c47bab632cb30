"""Success curves of one task as a uPlot chart: per method, the mean over seeds and its
bootstrap band (``report.curves.mean_band``, as in the report's figure, with its names, colours
and dashes: ``report.figures.line_look``)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import viser
import viser.uplot

from workbench.report.curves import mean_band
from workbench.report.figures import line_look

EPOCH_TICKS = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)  # whole epochs on the x axis
DASHES: dict[str, tuple[float, ...]] = {"-": (), "--": (8, 4), ":": (2, 3), "-.": (8, 3, 2, 3)}
"""matplotlib's line styles as uPlot's dash arrays (px)."""


def _rgba(color: str, alpha: float) -> str:
    r, g, b = (int(color[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r}, {g}, {b}, {alpha})"


def success_chart(
    gui: viser.GuiApi, curves: pd.DataFrame, task: str
) -> viser.GuiUplotHandle | viser.GuiMarkdownHandle:
    """The chart of ``task``'s curves (success in %, against epoch); a note when it has none."""
    of_task = curves[curves["task"] == task]
    if of_task.empty:
        return gui.add_markdown(f"no finished runs of {task}")
    epochs = np.sort(of_task["epoch"].unique()).astype(float)
    data: list[np.ndarray] = [epochs]
    series: list[viser.uplot.Series] = [{"label": "epoch"}]
    bands: list[viser.uplot.Band] = []
    for method, group in of_task.groupby("method"):
        look = line_look(str(method))
        color = look.colour
        band = mean_band(group).set_index("epoch").reindex(epochs)
        runs = group["run_id"].nunique()
        first = len(data)
        for column in ("mean", "low", "high"):
            data.append(100 * band[column].to_numpy(dtype=float))
        series += [
            {"label": f"{look.name} ({runs} run{'s' if runs > 1 else ''})", "stroke": color,
             "width": 2, "dash": DASHES[look.dashes]},
            {"label": f"{look.name} low", "stroke": _rgba(color, 0.3), "width": 1},
            {"label": f"{look.name} high", "stroke": _rgba(color, 0.3), "width": 1},
        ]  # fmt: skip
        bands.append({"series": (first + 2, first + 1), "fill": _rgba(color, 0.15)})
    return gui.add_uplot(
        data=tuple(data),
        series=tuple(series),
        bands=tuple(bands),
        title=f"test success (%): {task.removeprefix('workbench/')}",
        scales={"x": {"time": False}, "y": {"range": (0, 100)}},
        axes=({"incrs": EPOCH_TICKS}, {}),
        aspect=1.4,
    )

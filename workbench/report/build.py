"""`workbench report`: the success figure, the summary table and every curve, from MLflow."""

from __future__ import annotations

from pathlib import Path

from workbench.errors import WorkbenchInputError
from workbench.home import Home
from workbench.report.curves import success_curves, summary_table
from workbench.report.figures import success_figure
from workbench.report.tables import markdown_table
from workbench.tracking import Tracker


def build_report(home: Home, experiment: str) -> dict[str, Path]:
    """Writes ``reports/<experiment>/`` under the home: ``curves.csv``, ``summary.csv``,
    ``success.png``/``.svg`` and ``report.md``. Returns what it wrote, by name."""
    tracker = Tracker(home.tracking_uri, home.artifact_root)
    curves = success_curves(tracker, experiment)
    if curves.empty:
        raise WorkbenchInputError(
            f"experiment '{experiment}' holds no finished task runs in {home.tracking_uri}"
        )
    folder = home.root / "reports" / experiment.replace("/", "_")
    folder.mkdir(parents=True, exist_ok=True)
    summary = summary_table(curves)
    written = {"curves": folder / "curves.csv", "summary": folder / "summary.csv"}
    curves.to_csv(written["curves"], index=False)
    summary.to_csv(written["summary"], index=False)
    png, svg = success_figure(curves, folder / "success")
    written.update(figure_png=png, figure_svg=svg, report=folder / "report.md")
    written["report"].write_text(
        f"# {experiment}\n\n![test success](success.png)\n\n"
        "Mean over seeds [95 % bootstrap interval].\n\n"
        f"{markdown_table(summary)}\n"
    )
    return written

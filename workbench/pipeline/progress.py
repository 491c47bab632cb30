"""Live progress of a pipeline in the terminal (rich): counts by status, one line per running
stage with its epoch and latest success rate, and a line for every stage that starts, is
reused, finishes or fails (those lines also reach logs when the output is not a terminal)."""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

STATUS_STYLE = {
    "queued": "dim",
    "running": "cyan",
    "finished": "green",
    "reused": "blue",
    "not needed": "dim blue",
    "failed": "bold red",
    "skipped": "yellow",
}


class PipelineProgress:
    def __init__(
        self, stage_names: list[str], console: Console | None = None, jobs: int = 1
    ) -> None:
        self.console = console or Console(stderr=True)
        self.jobs = jobs
        self.status = dict.fromkeys(stage_names, "queued")
        self.fields: dict[str, dict[str, Any]] = {name: {} for name in stage_names}
        self.started: dict[str, float] = {}
        self.first_epoch: dict[str, int] = {}  # the epoch a stage started (or resumed) from
        self.durations: list[float] = []
        self._live = Live(
            get_renderable=self.render,
            console=self.console,
            refresh_per_second=4,
            transient=True,
        )

    def __enter__(self) -> PipelineProgress:
        self._live.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._live.__exit__(*exc)

    def set_status(self, name: str, status: str, note: str = "") -> None:
        self.status[name] = status
        if status == "running":
            self.started[name] = time.monotonic()
        elif status == "finished" and name in self.started:
            self.durations.append(time.monotonic() - self.started[name])
        line = Text.assemble((f"{status:>10} ", STATUS_STYLE[status]), name)
        if note:
            line.append(f"  {note}", style="dim")
        self.console.print(line)

    def note(self, text: str) -> None:
        """A line about the whole pipeline."""
        self.console.print(Text(text, style="dim"))

    def update(self, name: str, fields: dict[str, Any]) -> None:
        """New progress fields; a new epoch also gets a line of its own."""
        self.fields[name].update(fields)
        if "epoch" in fields:
            epoch = f"epoch {int(fields['epoch'])}"
            if fields.get("epochs"):
                epoch += f"/{int(fields['epochs'])}"
            success = fields.get("success")
            tail = "" if success is None else f"  success {success:.2f}"
            left = self.stage_seconds_left(name)
            if left is not None:
                tail += f"  about {_duration(left)} left"
            self.console.print(Text.assemble(("   epoch ", "dim"), name, f"  {epoch}{tail}"))

    def stage_seconds_left(self, name: str) -> float | None:
        """The stage's elapsed time scaled by its epochs to go (from this start: a resumed
        stage counts the epochs it ran since)."""
        fields = self.fields[name]
        epoch, epochs = fields.get("epoch"), fields.get("epochs")
        started = self.started.get(name)
        if not epoch or not epochs or started is None:
            return None
        done = epoch - self.first_epoch.setdefault(name, epoch - 1)
        if done <= 0:
            return None
        return (time.monotonic() - started) / done * (epochs - epoch)

    def render(self) -> Group:
        counts = Counter(self.status.values())
        summary = " · ".join(
            f"[{STATUS_STYLE[s]}]{counts[s]} {s}[/]" for s in STATUS_STYLE if counts[s]
        )
        table = Table(box=None, show_header=True, header_style="bold", pad_edge=False)
        for column in ("running stage", "epoch", "success", "elapsed"):
            table.add_column(column)
        now = time.monotonic()
        for name, status in self.status.items():
            if status != "running":
                continue
            fields = self.fields[name]
            epoch = fields.get("epoch")
            epochs = fields.get("epochs")
            epoch_text = (
                "" if epoch is None else f"{int(epoch)}" + (f"/{int(epochs)}" if epochs else "")
            )
            success = fields.get("success")
            table.add_row(
                name,
                epoch_text,
                "" if success is None else f"{success:.2f}",
                f"{now - self.started.get(name, now):.0f}s",
            )
        left = self.seconds_left()
        if left is not None:
            summary += f" · about {_duration(left)} left"
        return Group(Text.from_markup(summary), table)

    def seconds_left(self) -> float | None:
        """A rough estimate of the time left: each running stage's elapsed time scaled by its
        epochs to go, each queued stage at the mean duration of the stages finished so far
        (or projected from the running ones), shared among the parallel jobs."""
        now = time.monotonic()
        running = [n for n, status in self.status.items() if status == "running"]
        projected, remaining = [], 0.0
        for name in running:
            fields, elapsed = self.fields[name], now - self.started.get(name, now)
            done = fields.get("epoch", 0) / fields["epochs"] if fields.get("epochs") else 0.0
            if done > 0:
                projected.append(elapsed / done)
                remaining += elapsed * (1 - done) / done
        typical = self.durations or projected
        if not typical:
            return None
        mean = sum(typical) / len(typical)
        remaining += sum(
            max(mean - (now - self.started.get(n, now)), 0.0)
            for n in running
            if not self.fields[n].get("epoch")
        )
        queued = sum(status == "queued" for status in self.status.values())
        return (remaining + queued * mean) / self.jobs


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"

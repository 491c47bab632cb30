"""The live progress's estimate of the time left."""

from __future__ import annotations

import pytest

from workbench.pipeline import progress as progress_module
from workbench.pipeline.progress import PipelineProgress


def test_time_left_scales_running_stages_and_counts_queued_ones(monkeypatch):
    now = [1000.0]
    monkeypatch.setattr(progress_module.time, "monotonic", lambda: now[0])
    progress = PipelineProgress(["a", "b", "c", "d"], jobs=2)
    assert progress.seconds_left() is None, "nothing to estimate from yet"

    progress.set_status("a", "running")
    now[0] += 100.0
    progress.update("a", {"epoch": 5, "epochs": 10})
    # a: 100 s for half its epochs -> 100 s to go; b, c, d queued at a's projected 200 s
    assert progress.seconds_left() == pytest.approx((100 + 3 * 200) / 2)

    progress.set_status("b", "running")
    now[0] += 200.0
    progress.set_status("b", "finished")  # 200 s: the mean of the finished stages
    progress.update("a", {"epoch": 9, "epochs": 10})
    assert progress.seconds_left() == pytest.approx((300 / 9 + 2 * 200) / 2)


def test_an_epoch_line_says_how_long_its_stage_has_left(monkeypatch):
    from io import StringIO

    from rich.console import Console

    now = [0.0]
    monkeypatch.setattr(progress_module.time, "monotonic", lambda: now[0])
    output = StringIO()
    progress = PipelineProgress(["train/x"], Console(file=output, width=200), jobs=1)
    progress.set_status("train/x", "running")
    for epoch in (1, 2):
        now[0] += 30.0
        progress.update("train/x", {"epoch": epoch, "epochs": 10, "success": 0.5})
    assert progress.stage_seconds_left("train/x") == pytest.approx(240.0)
    assert "epoch 2/10  success 0.50  about 4 min left" in output.getvalue()

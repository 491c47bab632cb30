"""The stage functions of the workbench's pipelines: each adapts one library entry point to the
engine (config in, artifacts out, metrics and checkpoints through the stage context)."""

from __future__ import annotations

from workbench.pipeline.stage import CHECKPOINT_FILE, StageContext


def train_task(ctx: StageContext) -> dict[str, float]:
    """Train a task policy (``TaskRunConfig``); keeps its final checkpoint as the output."""
    import shutil

    from workbench.rl.trainer import train

    summary = train(ctx.config, ctx)
    shutil.copy2(ctx.checkpoint_dir / CHECKPOINT_FILE, ctx.output / "policy.pt")
    return summary

"""The stage functions of the workbench's pipelines: each adapts one library entry point to the
engine (config in, artifacts out, metrics and checkpoints through the stage context)."""

from __future__ import annotations

from workbench.pipeline.artifacts import atomic_path
from workbench.pipeline.stage import StageContext

POLICY_KEYS = ("agent", "history", "epoch", "env_steps")


def train_task(ctx: StageContext) -> dict[str, float]:
    """Train a task policy (``TaskRunConfig``); outputs ``policy.pt``: the networks, optimiser
    and normalisers of the last epoch and the test-success history (no replay buffer)."""
    import torch

    from workbench.rl.trainer import train

    summary = train(ctx.config, ctx)
    final = ctx.load_checkpoint()
    with atomic_path(ctx.output / "policy.pt") as temporary:
        torch.save({key: final[key] for key in POLICY_KEYS}, temporary)
    return summary

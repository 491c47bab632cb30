"""The stage engine: stages as functions of (config, inputs), cached by identity hash,
resumable from checkpoints, run in parallel worker processes, tracked in MLflow."""

from workbench.pipeline.runner import PipelineResult, run_pipeline, stage_identities, stage_order
from workbench.pipeline.stage import Stage, StageContext

__all__ = [
    "PipelineResult",
    "Stage",
    "StageContext",
    "run_pipeline",
    "stage_identities",
    "stage_order",
]

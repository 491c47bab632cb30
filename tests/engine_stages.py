"""Small real stages for the engine tests: a dataset and a regressor fitted over epochs.

Each appends a line to a trace file as a side effect, so a test can tell what really ran.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from pydantic import Field

from workbench.config import StrictModel
from workbench.files import atomic_path
from workbench.pipeline import StageContext

TRUE_WEIGHTS = np.array([1.0, -2.0, 0.5])


def trace(path: str, line: str) -> None:
    with open(path, "a") as handle:
        handle.write(line + "\n")


class DatasetConfig(StrictModel):
    trace: str
    samples: int = Field(256, ge=8)
    noise: float = 0.05
    seed: int = 0


def make_dataset(ctx: StageContext) -> dict[str, float]:
    cfg: DatasetConfig = ctx.config
    rng = np.random.default_rng(cfg.seed)
    x = rng.normal(size=(cfg.samples, 3))
    y = x @ TRUE_WEIGHTS + cfg.noise * rng.normal(size=cfg.samples)
    with atomic_path(ctx.output / "data.npz") as temporary:
        np.savez(temporary, x=x, y=y)
    trace(cfg.trace, "make_dataset")
    return {"samples": cfg.samples}


class FitConfig(StrictModel):
    trace: str
    epochs: int = Field(6, ge=1)
    lr: float = 0.1
    pause: float = 0.0
    fail: bool = False


def fit_regressor(ctx: StageContext) -> dict[str, float]:
    cfg: FitConfig = ctx.config
    Path(f"{cfg.trace}.pid").write_text(str(os.getpid()))  # the worker, for a test to kill
    if cfg.fail:
        raise RuntimeError("boom: this stage is configured to fail")
    data = np.load(ctx.inputs["data"] / "data.npz")
    x = torch.as_tensor(data["x"], dtype=torch.float32)
    y = torch.as_tensor(data["y"], dtype=torch.float32)
    model = torch.nn.Linear(3, 1)
    optimizer = torch.optim.SGD(model.parameters(), lr=cfg.lr)
    start = 0
    state = ctx.load_checkpoint()
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start = int(state["epoch"])
    loss = torch.tensor(float("nan"))
    for epoch in range(start, cfg.epochs):
        for batch in torch.split(torch.randperm(len(x)), 32):
            loss = torch.nn.functional.mse_loss(model(x[batch]).squeeze(-1), y[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        # as the trainer does: the epoch's metrics before the checkpoint that skips it on resume
        ctx.log_metrics({"loss": loss.item()}, step=epoch)
        ctx.save_checkpoint(
            {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "epoch": epoch + 1}
        )
        trace(cfg.trace, f"fit epoch {epoch}")
        ctx.progress(epoch=epoch + 1, epochs=cfg.epochs)
        time.sleep(cfg.pause)
    weights = model.weight.detach().squeeze(0).tolist()
    with atomic_path(ctx.output / "weights.json") as temporary:
        temporary.write_text(json.dumps(weights))
    return {"loss": loss.item()}


class RendezvousConfig(StrictModel):
    me: str  # stages with equal configs share one identity, so each peer names itself
    folder: str
    peers: list[str]
    timeout: float = 60.0


def rendezvous(ctx: StageContext) -> dict[str, float]:
    """Finishes only if every peer stage is running at the same time as this one."""
    cfg: RendezvousConfig = ctx.config
    folder = Path(cfg.folder)
    (folder / f"{cfg.me}.started").touch()
    deadline = time.monotonic() + cfg.timeout
    while not all((folder / f"{peer}.started").exists() for peer in cfg.peers):
        if time.monotonic() > deadline:
            raise TimeoutError(f"peers {cfg.peers} never ran alongside {cfg.me}")
        time.sleep(0.05)
    return {}


def two_stage_pipeline(trace_file: str, epochs: int = 6, pause: float = 0.0) -> list:
    from workbench.pipeline import Stage

    return [
        Stage("data", make_dataset, DatasetConfig(trace=trace_file), kind="test.data"),
        Stage(
            "fit",
            fit_regressor,
            FitConfig(trace=trace_file, epochs=epochs, pause=pause),
            needs=("data",),
            kind="test.fit",
        ),
    ]

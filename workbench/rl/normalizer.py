"""Running mean / std of inputs, with clipping, as in the HER baselines."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


class RunningNormalizer:
    """Normalises ``x`` to ``clip((x - mean) / max(std, eps), -clip, clip)``.

    Statistics accumulate in float64 sums over every sample ever seen; ``update`` refreshes the
    float32 tensors used by the networks.
    """

    def __init__(self, size: int, clip: float = 5.0, eps: float = 0.01) -> None:
        self.size = size
        self.clip = clip
        self.eps = eps
        self.sum = np.zeros(size)
        self.sumsq = np.zeros(size)
        self.count = 0
        self.mean = torch.zeros(size)
        self.std = torch.ones(size)

    def update(self, samples: np.ndarray) -> None:
        samples = np.asarray(samples, dtype=np.float64).reshape(-1, self.size)
        self.sum += samples.sum(axis=0)
        self.sumsq += np.square(samples).sum(axis=0)
        self.count += len(samples)
        mean = self.sum / self.count
        variance = np.maximum(self.eps**2, self.sumsq / self.count - np.square(mean))
        self.mean = torch.as_tensor(mean, dtype=torch.float32)
        self.std = torch.as_tensor(np.sqrt(variance), dtype=torch.float32)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp((x - self.mean) / self.std, -self.clip, self.clip)

    def to(self, device: torch.device) -> RunningNormalizer:
        """The statistics the networks read moved to ``device`` (in place)."""
        self.mean, self.std = self.mean.to(device), self.std.to(device)
        return self

    def state_dict(self) -> dict[str, Any]:
        return {
            "sum": torch.as_tensor(self.sum),
            "sumsq": torch.as_tensor(self.sumsq),
            "count": self.count,
            "mean": self.mean,
            "std": self.std,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.sum = state["sum"].numpy().copy()
        self.sumsq = state["sumsq"].numpy().copy()
        self.count = int(state["count"])
        self.mean = state["mean"].clone()
        self.std = state["std"].clone()

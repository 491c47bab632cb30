"""What the epoch loop asks of a method's learner, whatever its algorithm: to act, to say its
action size and compile time, and to save and restore itself. ``DDPGAgent`` is one; a method
with a learner of its own (PAS's meta-controller) brings another."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class Agent(Protocol):
    """A learner the frame (``EpochLoop``) trains: the method's trainer updates it, the frame
    evaluates, checkpoints and saves it."""

    compile_seconds: float
    """Seconds spent compiling its update before the first one (0: none)."""

    @property
    def action_dim(self) -> int:
        """The size of its actions (a checkpoint's and a policy file's third dim)."""
        ...

    def act(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Deterministic actions for a batch of observations and goals."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Everything that restores it: networks, optimisers, normalisers."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

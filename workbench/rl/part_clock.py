"""Where a training run's time goes: seconds accumulated per named part of its loop.

The trainer wraps each part of an epoch (acting, stepping the envs, storing, sampling, the
gradient and target updates, evaluation, checkpoints) in ``clock.part(name)``; the epoch's log
then holds each part in ms per env step (``time/ms_per_step/<part>``), beside the wall time
they must add up to, whose unattributed rest is ``time/ms_per_step/other``. A part costs two
``perf_counter`` calls (well under a microsecond), so every run keeps its own breakdown.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any, TypeVar

MS_PER_STEP = "time/ms_per_step/"

F = TypeVar("F", bound=Callable[..., Any])


class _Part:
    """``with clock.part(name):`` adds the block's seconds to ``name``."""

    __slots__ = ("clock", "name", "started")

    def __init__(self, clock: PartClock, name: str) -> None:
        self.clock, self.name, self.started = clock, name, 0.0

    def __enter__(self) -> None:
        self.started = time.perf_counter()

    def __exit__(self, *exc: object) -> None:
        self.clock.seconds[self.name] += time.perf_counter() - self.started


class PartClock:
    """Seconds per part since the last ``take``. A part may run inside another: ``inside``
    maps a part to the parts measured within it, whose seconds ``take`` takes out of it, so
    that no second counts twice."""

    def __init__(self, inside: dict[str, tuple[str, ...]] | None = None) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)
        self.inside = inside or {}
        self._parts: dict[str, _Part] = {}

    def part(self, name: str) -> _Part:
        found = self._parts.get(name)
        if found is None:
            found = self._parts[name] = _Part(self, name)
        return found

    def timed(self, name: str, function: F) -> F:
        """``function`` whose calls count as part ``name``."""
        part = self.part(name)

        def timed_call(*args: Any, **kwargs: Any) -> Any:
            with part:
                return function(*args, **kwargs)

        return timed_call  # type: ignore[return-value]

    def add(self, name: str, seconds: float) -> None:
        """Seconds measured elsewhere (an env's physics) as part ``name``."""
        self.seconds[name] += seconds

    def take(self, env_steps: int, wall_s: float) -> dict[str, float]:
        """The parts since the last ``take`` in ms per env step, with ``other`` the part of
        ``wall_s`` no part holds; the clock starts again from zero."""
        for parent, children in self.inside.items():
            if parent in self.seconds:
                self.seconds[parent] -= sum(self.seconds.get(child, 0.0) for child in children)
        per_step = 1000.0 / max(env_steps, 1)
        metrics = {f"{MS_PER_STEP}{name}": s * per_step for name, s in self.seconds.items()}
        metrics[f"{MS_PER_STEP}other"] = (wall_s - sum(self.seconds.values())) * per_step
        metrics[f"{MS_PER_STEP}total"] = wall_s * per_step
        self.seconds = defaultdict(float)
        return metrics

"""What a pipeline's stages will ask of the machine, checked before any of them starts.

Each field of a config has its own bound, but what fills memory is a product of fields: a
replay buffer of ``buffer_size`` transitions, a look-ahead tree of up to B^1 + ... + B^H nodes
whose last level is one batched call of the skill models. Both are estimated from the
stages' configs, for as many stages at once as ``--jobs`` runs, and set against the memory
this machine has available: a run that cannot fit is refused in one line naming the key and
the limit, not killed by the kernel an hour in.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

from pydantic import BaseModel

from workbench.errors import WorkbenchInputError
from workbench.models.skill_model import SkillModelConfig
from workbench.rl.config import DDPGConfig
from workbench.search.config import SearchConfig

STEP_BYTES = 4 * 64
"""A stored step of the replay buffer, bounded: the suite's widest step is 38 float32 values
(25-D observation, two 3-D goals, a 4-D action, its info), room kept for larger tasks."""
NODE_BYTES = 512
"""A tree node's record (state, sub-goal, u, Q, utility, parent)."""
ACTIVATIONS = 3
"""Float32 tensors of the widest layer's width alive per node in a level's batched call."""
FALLBACK_WIDTH = 1_000
"""The skill models' widest layer when no stage's config names it (the paper's T: 3 x 1000)."""


def available_memory() -> int:
    """Bytes of memory this machine can give without swapping (Linux's MemAvailable), or the
    physical memory where that is not reported."""
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    import os

    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _sections(config: BaseModel, prefix: str = "") -> Iterator[tuple[str, BaseModel]]:
    """Every config section under ``config`` (itself included), with its dotted key."""
    yield prefix, config
    for name in type(config).model_fields:
        value = getattr(config, name)
        if isinstance(value, BaseModel):
            yield from _sections(value, f"{prefix}{name}.")


def _gib(count: float) -> str:
    return f"{count / 2**30:,.1f} GiB"


def stage_memory(config: BaseModel, widest: int) -> tuple[int, str]:
    """The most memory one stage of ``config`` holds at once (bytes), and what holds it."""
    total, parts = 0, []
    for key, section in _sections(config):
        if isinstance(section, DDPGConfig):
            size = section.buffer_size * STEP_BYTES
            total += size
            parts.append(f"{key}buffer_size={section.buffer_size:,}: {_gib(size)}")
        if isinstance(section, SearchConfig):
            branching, height = section.branching_factor, section.max_height
            size = (
                section.worst_case_nodes() * NODE_BYTES
                + branching**height * widest * 4 * ACTIVATIONS
            )
            total += size
            parts.append(
                f"{key}branching_factor={branching} with {key}max_height={height}: trees of "
                f"up to {float(section.worst_case_nodes()):.3g} nodes, {_gib(size)}"
            )
    return total, "; ".join(parts)


def check_memory(
    configs: Sequence[tuple[str, BaseModel]], jobs: int, available: int | None = None
) -> None:
    """Refuse, in one line, stages (name, config) that cannot fit into the memory available
    when ``jobs`` of the largest run at once."""
    widths = [
        width
        for _, config in configs
        for _, section in _sections(config)
        if isinstance(section, SkillModelConfig)
        for width in (*section.successor_hidden, *section.success_hidden)
    ]
    widest = max(widths, default=FALLBACK_WIDTH)
    needs = sorted(
        ((*stage_memory(config, widest), name) for name, config in configs), reverse=True
    )
    if not needs:
        return
    available = available_memory() if available is None else available
    together = needs[: max(1, jobs)]
    total = sum(size for size, _, _ in together)
    if total <= available:
        return
    size, what, name = needs[0]
    runs = f"; {len(together)} such stages at once (--jobs {jobs}) need {_gib(total)}"
    raise WorkbenchInputError(
        f"stage '{name}' needs about {_gib(size)} of memory ({what})"
        f"{runs if len(together) > 1 else ''}, over the {_gib(available)} available here; "
        "lower the value, or --jobs"
    )

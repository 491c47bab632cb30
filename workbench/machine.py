"""What a benchmark ran on, printed with every figure."""

from __future__ import annotations

import contextlib
import os
import platform
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path


def cpu_model() -> str:
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


VECTOR_EXTENSIONS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "amx_tile")


def cpu_vector_extensions() -> list[str]:
    """The vector extensions the CPU reports (results differ between them, not only speeds)."""
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.is_file():
        return []
    for line in cpuinfo.read_text().splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return [name for name in VECTOR_EXTENSIONS if name in flags]
    return []


def package_version(package: str) -> str:
    """The installed version of ``package``, or "not installed"."""
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def machine_info() -> dict[str, object]:
    version = package_version
    return {
        "cpu": cpu_model(),
        "cpu_vector_extensions": cpu_vector_extensions(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": version("torch"),
        "mujoco": version("mujoco"),
        "stable_baselines3": version("stable-baselines3"),
        "torch_threads": 1,
    }


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """One intra-op thread (what `machine_info` reports for the benchmarks), then restore: as a
    context or a decorator."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)

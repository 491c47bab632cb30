"""Tables in the terminal: numbers with their significant digits, and piped output that keeps
each row on one line (rich's default, 80 columns, wraps rows and cuts headers)."""

from __future__ import annotations

import math
import sys
from typing import Any

from rich.console import Console

PIPED_WIDTH = 10_000
"""Columns of a console whose output is piped: as wide as any table needs."""


def table_console(stderr: bool = False) -> Console:
    """A console for tables: a terminal's own width, or, piped, each table's natural width."""
    stream = sys.stderr if stderr else sys.stdout
    return Console(stderr=stderr, width=None if stream.isatty() else PIPED_WIDTH)


def cell_text(value: Any) -> str:
    """A table cell: a whole float as an integer, another float to four significant digits
    (a learning rate of 4.43e-4 stays readable), None empty."""
    if isinstance(value, float):
        if math.isfinite(value) and value.is_integer() and abs(value) < 1e15:
            return str(int(value))
        return f"{value:.4g}"
    return "" if value is None else str(value)

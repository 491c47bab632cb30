"""Errors a user can fix: the CLI prints them as one line and exits with status 2."""


class WorkbenchInputError(ValueError):
    """Bad input (config, CLI value, file, checkpoint), detected before any work starts.

    The message is one line naming the bad value and what is allowed.
    """


def first_line(error: BaseException, limit: int = 300) -> str:
    """An exception's message cut to its first line (at most ``limit`` characters), for a
    one-line report of an error raised by a library."""
    text = str(error).strip()
    return text.splitlines()[0][:limit] if text else ""


MAX_UNPACKED_MIB = 256
"""What one bundle may unpack to unless the importer raises it: the largest real bundle, the
paper's skill library, unpacks to 16 MiB, a task run's to about 1 MiB."""

MAX_JOBS = 64
"""The most worker processes one command starts (each a training run with its envs)."""


MAX_SHOWN = 80
"""The most characters of a bad value an error message repeats."""


def cut(text: str, limit: int = MAX_SHOWN) -> str:
    """``text`` cut to about ``limit`` characters, saying how long it was (a 10,000-character
    value stays one readable line)."""
    return text if len(text) <= limit else f"{text[: limit - 15]}... ({len(text):,} chars)"


def shown(value: object, limit: int = MAX_SHOWN) -> str:
    """A value as an error message names it: its repr, cut to ``limit`` characters."""
    return cut(repr(value), limit)

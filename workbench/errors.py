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


MAX_JOBS = 64
"""The most worker processes one command starts (each a training run with its envs)."""

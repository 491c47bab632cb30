"""Errors a user can fix: the CLI prints them as one line and exits with status 2."""


class WorkbenchInputError(ValueError):
    """Bad input (config, CLI value, file, checkpoint), detected before any work starts.

    The message is one line naming the bad value and what is allowed.
    """


MAX_JOBS = 64
"""The most worker processes one command starts (each a training run with its envs)."""

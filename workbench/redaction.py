"""Passwords out of everything printed or logged: one redaction for every URL the workbench or
a library it calls shows (tracking URIs, Optuna storages, error messages holding either).
Light on purpose: the CLI imports it without MLflow or Optuna."""

from __future__ import annotations

import re

# user:password@ in a URL, however malformed the rest ("postgresql:/u:pw@host"); the password
# runs to the last "@" before the path, so one holding "@" is hidden whole
_USERINFO = re.compile(r"(^|[/:])([^/:@\s]*):([^/\s]*)@")
# query parameters that carry a secret (?password=..., &token=...)
_SECRET_PARAMETER = re.compile(
    r"(?i)([?&;](?:password|passwd|pwd|pass|secret|token|api_key|apikey)=)[^&;#\s'\"]*"
)


def redacted(text: str) -> str:
    """``text`` (a URL, or a message holding URLs) with every password in a URL's user info
    or in a secret-naming query parameter replaced by ``***``, for printing and logging."""
    text = _USERINFO.sub(lambda m: f"{m.group(1)}{m.group(2)}:***@", text)
    return _SECRET_PARAMETER.sub(lambda m: f"{m.group(1)}***", text)

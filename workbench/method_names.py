"""The registered methods' names, without their code: the CLI's ``--method`` choices are read
from here at start-up, before torch is imported. ``workbench.methods`` registers each one
(a test keeps the two equal)."""

from __future__ import annotations

from typing import Literal

Method = Literal["her", "her_paramnoise", "pas", "her_pas", "herlase"]
"""A method's name (``workbench.methods.METHODS``' keys)."""

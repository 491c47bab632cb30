"""The methods' names, without their code: the CLI's ``--method`` choices are read from here
at start-up, before torch is imported. The built-in ones are ``workbench.methods``' folders, a
plug-in's come from its package's entry points (``workbench.plugins``), read from metadata
without loading it; a test keeps them equal to ``workbench.methods.METHODS``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from workbench.plugins import plugin_names

BUILTIN_METHODS = ("her", "her_paramnoise", "pas", "her_pas", "herlase")
METHOD_NAMES = (*BUILTIN_METHODS, *plugin_names("method"))

if TYPE_CHECKING:
    Method = str
else:
    Method = Literal[METHOD_NAMES]
    """A method's name (``workbench.methods.METHODS``' keys)."""

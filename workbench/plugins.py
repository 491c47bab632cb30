"""Methods and tasks from other packages, through the ``workbench.plugins`` entry-point group.

A plug-in package declares one entry point per thing it adds, named by it: a method by its
name, a task by its env id (which holds a ``/``, a method name cannot)::

    [project.entry-points."workbench.plugins"]
    her_random = "her_random_plugin.method:register"
    "her_random_plugin/PickAndMoveWide-v0" = "her_random_plugin.task:register"

The value is a function that calls ``workbench.register_method`` or ``workbench.register_task``
(or a module whose import does). Tasks load when ``workbench.envs.registry`` is first
imported, methods when ``workbench.methods`` is, so the run schema holds a plug-in's config
section. The names come from the installed packages' metadata without loading anything, so
``--help`` lists a plug-in's method and stays free of torch (docs/extending.md).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from importlib.metadata import EntryPoint, entry_points
from typing import Literal

from workbench.errors import WorkbenchInputError

GROUP = "workbench.plugins"

Kind = Literal["method", "task"]


def _kind(entry_point: EntryPoint) -> Kind:
    return "task" if "/" in entry_point.name else "method"


@cache
def plugin_entry_points() -> tuple[EntryPoint, ...]:
    """The installed packages' entry points of ``GROUP``, read from their metadata."""
    return tuple(entry_points(group=GROUP))


def plugin_names(kind: Kind) -> tuple[str, ...]:
    """The method names or task env ids the installed plug-ins declare (nothing is loaded)."""
    return tuple(ep.name for ep in plugin_entry_points() if _kind(ep) == kind)


def load_plugins(kind: Kind, registered: Callable[[str], bool]) -> None:
    """Load every entry point of ``kind``; an input error where loading one fails or leaves
    its name unregistered (``registered(name)`` false)."""
    for entry_point in plugin_entry_points():
        if _kind(entry_point) != kind:
            continue
        where = f"plug-in entry point '{entry_point.name} = {entry_point.value}'"
        try:
            loaded = entry_point.load()
            if callable(loaded):
                loaded()
        except WorkbenchInputError as error:
            raise WorkbenchInputError(f"{where}: {error}") from None
        except Exception as error:  # a plug-in's own failure, whatever its type
            raise WorkbenchInputError(f"{where} failed: {type(error).__name__}: {error}") from error
        if not registered(entry_point.name):
            raise WorkbenchInputError(
                f"{where} registered no {kind} named '{entry_point.name}' (an entry point is "
                f"named by the {'env id' if kind == 'task' else 'method name'} it registers)"
            )

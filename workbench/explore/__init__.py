"""Exploration strategies behind one interface (see ``base.Explorer``); a run's explorer is
made by ``workbench.explore.make.make_explorer``."""

from __future__ import annotations

from workbench.explore.base import Explorer, Policy

__all__ = ["Explorer", "Policy"]

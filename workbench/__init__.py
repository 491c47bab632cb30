"""workbench: look-ahead exploration over learned skill dynamics, as a research workbench."""

__version__ = "0.1.0"

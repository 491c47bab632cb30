"""HER (Andrychowicz et al.): DDPG + HER explored by epsilon-uniform and Gaussian action noise."""

from __future__ import annotations

from workbench.methods.her.explorer import explorer_for_run
from workbench.methods.spec import step_method

SPECS = {"her": step_method("HER", explorer_for_run)}

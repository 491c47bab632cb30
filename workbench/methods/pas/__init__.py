"""PAS (Hausknecht and Stone) and HER-PAS: DDPG over the skills as parameterized macro-actions,
with a trainer of their own on the epoch loop."""

from __future__ import annotations

from workbench.methods.pas.config import MacroConfig
from workbench.methods.pas.trainer import train_pas
from workbench.methods.spec import MethodSpec

SPECS = {
    name: MethodSpec(label, True, train_pas, sections={"macro": MacroConfig}, chooses_skills=True)
    for name, label in (("pas", "PAS"), ("her_pas", "HER-PAS"))
}

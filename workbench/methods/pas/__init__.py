"""PAS (Hausknecht and Stone) and HER-PAS: DDPG over the skills as parameterized macro-actions,
with a trainer of their own on the epoch loop."""

from __future__ import annotations

from workbench.methods.pas.config import MacroConfig
from workbench.methods.pas.trainer import evaluate_macro_policy, train_her_pas, train_pas
from workbench.methods.spec import MethodSpec, Section

SPECS = {
    name: MethodSpec(
        label,
        True,
        train,
        sections={"macro": Section(MacroConfig, "the meta-controller")},
        evaluate=evaluate_macro_policy,
    )
    for name, label, train in (("pas", "PAS", train_pas), ("her_pas", "HER-PAS", train_her_pas))
}

"""HER + ParamNoise (Plappert et al.): DDPG + HER explored by adaptive noise on the actor's
weights."""

from __future__ import annotations

from workbench.methods.her_paramnoise.config import ParamNoiseConfig
from workbench.methods.her_paramnoise.explorer import explorer_for_run
from workbench.methods.spec import Section, step_method

SPECS = {
    "her_paramnoise": step_method(
        "HER + ParamNoise",
        explorer_for_run,
        sections={"param_noise": Section(ParamNoiseConfig, "parameter noise")},
        # Plappert et al.: the perturbation of a normalised layer stays meaningful
        layer_norm=True,
    )
}

"""The skill library's section of a profile: training, outcome collection and model fitting."""

from __future__ import annotations

from pydantic import Field, model_validator

from workbench.config import MAX_COUNT, Seed, StrictModel
from workbench.models.skill_model import SkillModelConfig
from workbench.rl.config import HERConfig, TrainConfig
from workbench.skills.collect import CollectConfig


class SkillEpochs(StrictModel):
    """Training epochs of each skill (16 episodes each, as every epoch)."""

    transit: int = Field(60, ge=1, le=MAX_COUNT)
    grasp: int = Field(40, ge=1, le=MAX_COUNT)
    transfer: int = Field(30, ge=1, le=MAX_COUNT)


def _skill_training() -> TrainConfig:
    return TrainConfig(her=HERConfig(strategy="future", replay_k=4))


class SkillLibraryConfig(StrictModel):
    """How the three skills are trained, their outcomes recorded and T and u fitted. The
    library always holds all three; a skill set (K1, K2, K3) picks from it per task run."""

    seed: Seed = Field(0, description="seeds skill training, collection and fitting")
    epochs: SkillEpochs = SkillEpochs()
    train: TrainConfig = Field(
        default_factory=_skill_training,
        description="DDPG + HER settings of every skill ('epochs' comes from skills.epochs); "
        "default: 'future' relabelling with replay_k 4",
    )
    final_eval_episodes: int = Field(
        100,
        ge=1,
        le=MAX_COUNT,
        description="deterministic test episodes after training, for the skill's score",
    )
    collect: CollectConfig = CollectConfig()
    models: SkillModelConfig = SkillModelConfig()

    @model_validator(mode="after")
    def _epochs_per_skill(self) -> SkillLibraryConfig:
        """Each skill's epochs come from ``skills.epochs``; a value given in ``skills.train``
        would be replaced without a word, so it is refused (the default, which a dumped and
        reloaded config carries, passes)."""
        if self.train.epochs != TrainConfig.model_fields["epochs"].default:
            raise ValueError(
                f"skills.train.epochs={self.train.epochs} would be ignored: each skill's epochs "
                "are skills.epochs.transit, skills.epochs.grasp and skills.epochs.transfer"
            )
        return self

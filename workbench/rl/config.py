"""Configuration of the DDPG + HER learner. Defaults follow the paper; where the paper is silent
they follow its authors' code or the HER paper it builds on (see docs/fidelity.md)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from workbench.config import (
    MAX_BATCH,
    MAX_COUNT,
    MAX_ENVS,
    MAX_RATE,
    MAX_UPDATES,
    MAX_WEIGHT,
    MAX_WIDTH,
    StrictModel,
)

EnvStepping = Literal["serial", "threads", "processes"]


class NetworkConfig(StrictModel):
    hidden: list[Annotated[int, Field(ge=1, le=MAX_WIDTH)]] = Field(
        [64, 64, 64], min_length=1, max_length=16, description="hidden layer widths"
    )
    layer_norm: bool = Field(False, description="LayerNorm after each hidden layer (authors' code)")
    critic_action: Literal["input", "first_hidden"] = Field(
        "input",
        description="where the critic takes the action: with the state at its input, or after "
        "the first hidden layer as the authors' code does",
    )


class DDPGConfig(StrictModel):
    actor_lr: float = Field(
        1e-3, gt=0, le=MAX_RATE, description="Adam learning rate of the actor (paper)"
    )
    critic_lr: float = Field(
        1e-3,
        gt=0,
        le=MAX_RATE,
        description="Adam learning rate of the critic; the paper prints 1e-4, its code and the "
        "HER paper use 1e-3",
    )
    gamma: float = Field(0.98, gt=0, lt=1, description="discount factor")
    polyak: float = Field(
        0.95, ge=0, lt=1, description="target <- polyak * target + (1 - polyak) * online"
    )
    batch_size: int = Field(128, ge=1, le=MAX_BATCH, description="transitions per gradient update")
    action_l2: float = Field(
        1.0, ge=0, le=MAX_WEIGHT, description="weight of the actor's squared-action penalty"
    )
    clip_target: bool = Field(True, description="clip target Q to [-1/(1-gamma), 0]")
    obs_clip: float = Field(
        5.0, gt=0, le=MAX_WEIGHT, description="normalised inputs are clipped to +-obs_clip"
    )
    buffer_size: int = Field(
        1_000_000,
        ge=1,
        le=20_000_000,  # 20 M transitions of a 25-D task take about 5 GB
        description="replay capacity in transitions",
    )
    target_update: Literal["per_cycle", "per_update"] = Field(
        "per_cycle",
        description="when the targets take their polyak step: once after each cycle's updates "
        "(the HER baselines) or after every update (the authors' code: update_target_net() "
        "after each train step, in HER/ddpg/training_look_ahead.py)",
    )
    action_penalty_on: Literal["action", "pre_activation"] = Field(
        "action",
        description="what the actor's L2 penalty (action_l2) reads: its tanh-bounded actions "
        "(the HER baselines) or their pre-activation (the authors' code, HER/ddpg/ddpg.py)",
    )
    done_on_success: bool = Field(
        False,
        description="the TD target does not bootstrap past a transition that reaches its goal "
        "(a relabelled one too: read off each sampled transition's reward): the paper's and "
        "its code's done on success, as the value sees it; the episodes still run to their "
        "time limit",
    )
    compile: bool = Field(
        False,
        exclude=True,  # not part of a run's identity: the same update, fused
        description="run each update's losses through torch.compile (inductor's C++ kernels, "
        "needs a C++ compiler; about a minute to compile once per process): the same "
        "update up to float rounding, fewer and fused ops; for the DDPG + HER methods",
    )


class HERConfig(StrictModel):
    strategy: Literal["final", "future", "none"] = Field(
        "final",
        description="relabelling: 'final' (the episode's last achieved goal, as the paper and "
        "its code do), 'future' (a later achieved goal of the same episode, the HER paper's "
        "best), 'none' (plain DDPG)",
    )
    replay_k: int = Field(
        1,
        ge=1,
        le=1_000,
        description="relabelled : original samples in a batch is replay_k : 1 (1 = the authors' "
        "original + relabelled copy of every transition; the HER paper uses 4 with 'future')",
    )


class NoiseConfig(StrictModel):
    random_eps: float = Field(0.3, ge=0, le=1, description="probability of a uniform random action")
    noise_std: float = Field(
        0.2, ge=0, le=MAX_WEIGHT, description="std of Gaussian noise on policy actions"
    )
    grip: Literal["noisy", "policy"] = Field(
        "noisy",
        description="the gripper command (a 4-D action's last) in the exploratory actions of "
        "this noise (HER's, and HERLASE's between skill calls; not param noise's): noisy, "
        "perturbed and drawn at random like the motion (the paper, HER); policy, the policy's "
        "own, so that noise never opens the fingers on a held object (ours)",
    )


class TrainConfig(StrictModel):
    """One DDPG + HER training run: epochs x cycles x (env steps, then updates)."""

    epochs: int = Field(
        50, ge=1, le=100_000, description="epochs of training; test success is logged after each"
    )
    episodes_per_epoch: int = Field(
        16,
        ge=1,
        le=MAX_COUNT,
        description="environment interaction per epoch, in episodes (paper: 16)",
    )
    cycles: int = Field(20, ge=1, le=MAX_COUNT, description="cycles per epoch (paper: 20)")
    updates_per_cycle: int = Field(
        40, ge=0, le=MAX_UPDATES, description="gradient updates per cycle (paper: 40)"
    )
    n_envs: int = Field(2, ge=1, le=MAX_ENVS, description="environments stepped together")
    env_stepping: EnvStepping = Field(
        "serial",
        exclude=True,  # not part of a run's identity: it changes the speed, not the result
        description="where the n_envs environments step: one after another in the learner's "
        "thread ('serial'), each on a thread of its own ('threads': MuJoCo releases the GIL "
        "while it steps, no pipe in between) or each in a process of its own ('processes'); "
        "the same episodes bit for bit, faster where cores are free",
    )
    eval_episodes: int = Field(
        20, ge=1, le=MAX_COUNT, description="deterministic test episodes per epoch"
    )
    video_every: int | None = Field(
        None,
        ge=1,
        le=100_000,
        exclude=True,  # not part of a run's identity: its episodes are on envs of their own
        description="every N epochs, one more test episode (its own env, seeded apart) "
        "rendered to an MP4 logged to the run's MLflow artifacts under videos/ (CleanRL's "
        "--capture-video); needs an OpenGL backend (MUJOCO_GL=egl without a display)",
    )
    episode_length: int | None = Field(
        None, ge=1, le=10_000, description="steps per episode; default: the env's own time limit"
    )
    save_buffer: bool = Field(
        True,
        description="include the replay buffer in checkpoints, so that a resumed run continues "
        "exactly as an uninterrupted one (a few MB for the paper's budgets)",
    )
    network: NetworkConfig = NetworkConfig()
    ddpg: DDPGConfig = DDPGConfig()
    her: HERConfig = HERConfig()
    noise: NoiseConfig = NoiseConfig()

    @model_validator(mode="after")
    def _episodes_fill_envs(self) -> TrainConfig:
        if self.episodes_per_epoch % self.n_envs:
            raise ValueError(
                f"episodes_per_epoch ({self.episodes_per_epoch}) must be a multiple of "
                f"n_envs ({self.n_envs})"
            )
        return self

"""HER + parameter noise: the perturbation, its adaptation, learning, exact resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench.methods import train
from workbench.methods.her_paramnoise.config import ParamNoiseConfig
from workbench.methods.her_paramnoise.explorer import ParamNoiseExplorer
from workbench.rl.config import DDPGConfig, NetworkConfig, TrainConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.memory_context import InMemoryContext
from workbench.run_config import TaskRunConfig


def explorer(**config) -> ParamNoiseExplorer:
    torch.manual_seed(0)
    agent = DDPGAgent(10, 3, 4, NetworkConfig(layer_norm=True), DDPGConfig())
    rng = np.random.default_rng(0)
    return ParamNoiseExplorer(
        agent, ParamNoiseConfig(**config), 4, rng, torch.Generator().manual_seed(0)
    )


def test_perturbation_moves_linear_weights_by_sigma_and_leaves_layer_norm():
    noise = explorer(initial_std=0.05)
    noise.start_episodes(np.array([0]))
    actor, perturbed = noise.agent.actor.state_dict(), noise.perturbed.state_dict()
    for key in actor:
        difference = (perturbed[key] - actor[key]).flatten()
        if "norms" in key:
            assert torch.equal(perturbed[key], actor[key]), key
        elif difference.numel() > 100:
            assert difference.std().item() == pytest.approx(0.05, rel=0.2), key


def test_sigma_adapts_towards_the_target_distance():
    obs = {
        "observation": np.random.default_rng(1).normal(size=(64, 10)),
        "desired_goal": np.zeros((64, 3)),
    }
    close = explorer(initial_std=1e-4, target_delta=0.2)
    close.start_episodes(np.array([0]))
    close.act(obs, None, 0.0)
    close.start_episodes(np.array([0]))
    assert close.std == pytest.approx(1e-4 * 1.01) and close.distance < 0.2
    far = explorer(initial_std=3.0, target_delta=0.2)
    far.start_episodes(np.array([0]))
    actions = far.act(obs, None, 0.0)
    assert not np.allclose(actions, far.agent.act(obs["observation"], obs["desired_goal"]))
    far.start_episodes(np.array([0]))
    assert far.std == pytest.approx(3.0 / 1.01) and far.distance > 0.2


def reach(epochs: int) -> TaskRunConfig:
    return TaskRunConfig(
        env="FetchReach-v4",
        method="her_paramnoise",
        train=TrainConfig(epochs=epochs, eval_episodes=10),
    )


@pytest.mark.slow
def test_her_with_parameter_noise_learns_fetch_reach():
    ctx = InMemoryContext()
    summary = train(reach(6), ctx).summary
    assert ctx.metrics[1]["test/success_rate"] <= 0.2
    assert summary["final/test_success_best"] >= 0.5


@pytest.mark.slow
def test_resumed_parameter_noise_run_continues_exactly():
    whole = InMemoryContext()
    train(reach(2), whole)
    parted = InMemoryContext()
    train(reach(1), parted)
    train(reach(2), parted)  # resumes from the epoch-1 checkpoint
    for key in ("test/success_rate", "train/critic_loss", "explore/param_noise_std"):
        assert parted.metrics[1][key] == whole.metrics[1][key], key

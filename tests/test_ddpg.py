"""The DDPG agent's twin critics (``ddpg.twin_critics``): the TD target takes the smaller of
the two target critics' values, both critics learn towards it, and a checkpoint carries both."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench.rl.config import DDPGConfig, NetworkConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.her_buffer import Batch

OBS, GOAL, ACTION = 6, 3, 4


def agent(twin: bool) -> DDPGAgent:
    torch.manual_seed(0)
    config = DDPGConfig(twin_critics=twin, action_l2=0.0)
    return DDPGAgent(OBS, GOAL, ACTION, NetworkConfig(hidden=[16, 16]), config)


def batch(size: int = 32) -> Batch:
    rng = np.random.default_rng(0)
    return Batch(
        obs=rng.normal(size=(size, OBS)).astype(np.float32),
        goal=rng.normal(size=(size, GOAL)).astype(np.float32),
        action=rng.uniform(-1, 1, size=(size, ACTION)).astype(np.float32),
        reward=-np.ones(size, np.float32),
        next_obs=rng.normal(size=(size, OBS)).astype(np.float32),
    )


def constant_head(critic: torch.nn.Module, value: float) -> None:
    """Make a critic answer ``value`` whatever its input."""
    with torch.no_grad():
        critic.head.weight.zero_()
        critic.head.bias.fill_(value)


@pytest.mark.parametrize(("first", "second"), [(-2.0, -10.0), (-10.0, -2.0)])
def test_the_td_target_is_the_smaller_target_value(first, second):
    twin = agent(twin=True)
    assert twin.twin is not None and twin.twin_target is not None
    constant_head(twin.critic_target, first)
    constant_head(twin.twin_target, second)
    data = batch()
    inputs = twin.inputs(data.obs, data.goal)
    actions = torch.as_tensor(data.action)
    with torch.no_grad():
        q1, q2 = twin.critic(inputs, actions), twin.twin(inputs, actions)
    target = -1.0 + twin.config.gamma * min(first, second)
    expected = ((q1 - target) ** 2).mean() + ((q2 - target) ** 2).mean()
    logged = twin.update(data)
    assert logged["critic_loss"] == pytest.approx(expected.item(), rel=1e-5)


def test_both_critics_learn_and_one_critic_stays_as_it_was():
    single, twin = agent(twin=False), agent(twin=True)
    assert single.twin is None and "twin" not in single.state_dict()
    # the second critic is made after everything a single-critic agent makes: same first nets
    for name in ("actor", "critic"):
        for a, b in zip(
            getattr(single, name).parameters(), getattr(twin, name).parameters(), strict=True
        ):
            torch.testing.assert_close(a, b)
    assert twin.twin is not None
    before = [p.clone() for p in twin.twin.parameters()]
    twin.update(batch())
    assert any(not torch.equal(a, b) for a, b in zip(before, twin.twin.parameters(), strict=True))


def test_a_checkpoint_carries_both_critics_and_their_targets():
    trained = agent(twin=True)
    for _ in range(3):
        trained.update(batch())
        trained.update_targets()
    restored = agent(twin=True)
    restored.load_state_dict(trained.state_dict())
    for name in ("critic", "twin", "critic_target", "twin_target"):
        for a, b in zip(
            getattr(trained, name).parameters(), getattr(restored, name).parameters(), strict=True
        ):
            torch.testing.assert_close(a, b)
    data = batch()
    assert restored.update(data) == trained.update(data)

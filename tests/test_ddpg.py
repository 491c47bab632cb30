"""The DDPG agent: its TD target, its checkpoint, its flat parameters (Adam's steps bit for
bit), and its compiled update (``ddpg.compile``), its eager one up to float rounding."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from workbench.rl.config import DDPGConfig, NetworkConfig
from workbench.rl.ddpg import DDPGAgent
from workbench.rl.her_buffer import Batch

OBS, GOAL, ACTION = 6, 3, 4


def agent() -> DDPGAgent:
    torch.manual_seed(0)
    config = DDPGConfig(action_l2=0.0)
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


@pytest.mark.parametrize("value", [-2.0, -10.0, -60.0])
def test_the_td_target_is_the_reward_plus_the_discounted_clipped_target_value(value):
    model = agent()
    constant_head(model.critic_target, value)
    data = batch()
    inputs = model.inputs(data.obs, data.goal)
    with torch.no_grad():
        q = model.critic(inputs, torch.as_tensor(data.action))
    target = max(-1.0 + model.config.gamma * value, model.q_min)
    logged = model.update(data)
    assert logged["critic_loss"] == pytest.approx(((q - target) ** 2).mean().item(), rel=1e-5)


@pytest.mark.parametrize("done_on_success", [False, True])
def test_done_on_success_cuts_the_target_of_the_transitions_that_reach_their_goal(
    done_on_success,
):
    """Half the batch reaches its goal (reward 0): with ``done_on_success`` their target is
    0 whatever the target critic says, without it 0 + gamma * Q'; the others' is -1 + gamma *
    Q' either way."""
    torch.manual_seed(0)
    config = DDPGConfig(action_l2=0.0, done_on_success=done_on_success)
    model = DDPGAgent(OBS, GOAL, ACTION, NetworkConfig(hidden=[16, 16]), config)
    value = -10.0
    constant_head(model.critic_target, value)
    data = batch()
    data.reward[::2] = 0.0
    inputs = model.inputs(data.obs, data.goal)
    with torch.no_grad():
        q = model.critic(inputs, torch.as_tensor(data.action))
    bootstrapped = torch.as_tensor(data.reward) + config.gamma * value
    reached = torch.as_tensor(data.reward == 0)
    target = torch.where(reached, 0.0, bootstrapped) if done_on_success else bootstrapped
    logged = model.update(data)
    assert logged["critic_loss"] == pytest.approx(((q - target) ** 2).mean().item(), rel=1e-5)


def test_a_checkpoint_carries_the_networks_and_their_targets():
    trained = agent()
    for _ in range(3):
        trained.update(batch())
        trained.update_targets()
    restored = agent()
    restored.load_state_dict(trained.state_dict())
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for a, b in zip(
            getattr(trained, name).parameters(), getattr(restored, name).parameters(), strict=True
        ):
            torch.testing.assert_close(a, b)
    data = batch()
    assert restored.update(data) == trained.update(data)


@pytest.mark.slow
def test_the_compiled_update_is_the_eager_update_up_to_rounding():
    """The same agent updated eagerly and through torch.compile, the authors' networks (layer
    norm, the action after the first layer) and done on success: the same losses and the
    same weights after a few updates, to float rounding, and the eager agent's weights moved
    by them."""
    network = NetworkConfig(hidden=[16, 16], layer_norm=True, critic_action="first_hidden")
    agents = []
    for compiled in (False, True):
        torch.manual_seed(0)
        config = DDPGConfig(compile=compiled, done_on_success=True)
        agents.append(DDPGAgent(OBS, GOAL, ACTION, network, config))
    eager, compiled = agents
    before = [p.clone() for p in eager.actor.parameters()]
    data = batch()
    data.reward[::2] = 0.0  # half of it at its goal: done_on_success's discount, a tensor
    for step in range(3):
        losses = [agent.update(data) for agent in agents]
        assert losses[0] == pytest.approx(losses[1], rel=1e-4, abs=1e-6), step
        eager.update_targets()
        compiled.update_targets()
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for mine, theirs in zip(
            getattr(eager, name).parameters(), getattr(compiled, name).parameters(), strict=True
        ):
            torch.testing.assert_close(mine, theirs, rtol=1e-4, atol=1e-5)
    assert not all(torch.equal(p, q) for p, q in zip(before, eager.actor.parameters(), strict=True))


def test_adam_over_the_flat_parameters_takes_the_per_layer_steps_bit_for_bit():
    """One flat parameter per network (what the agent's Adam steps) gives the very weights
    an Adam over each layer's parameters gives, bit for bit, update after update."""
    flat = agent()
    layered = copy.deepcopy(flat)
    per_layer = [list(layered.actor.parameters()), list(layered.critic.parameters())]
    layered.optim = torch.optim.Adam(
        [{"params": per_layer[0], "lr": 1e-3}, {"params": per_layer[1], "lr": 1e-3}], fused=True
    )
    for flat_parameter, params in zip(layered.flat_parameters, per_layer, strict=True):
        flat_parameter.grad = None
        for p in params:  # the per-layer optimiser's gradients are tensors of their own
            p.grad = None
    layered.flat_parameters = []  # update() zeroes nothing; the per-layer grads are None
    before = [p.clone() for p in flat.critic.parameters()]
    for _ in range(3):
        layered.optim.zero_grad(set_to_none=True)
        torch.manual_seed(1)
        layered.update(batch())
        torch.manual_seed(1)
        flat.update(batch())
    for mine, theirs in zip(flat.critic.parameters(), layered.critic.parameters(), strict=True):
        assert torch.equal(mine, theirs)
    assert not all(torch.equal(p, q) for p, q in zip(before, flat.critic.parameters(), strict=True))


def test_a_policy_file_loads_without_its_optimiser_state():
    """Acting needs the networks and the normalisers: a policy's state whose optimiser
    entry is not this agent's (a file written before the flat parameters) still loads."""
    source = agent()
    source.update(batch())
    state = source.state_dict()
    state["optim"] = {"state": {}, "param_groups": []}
    loaded = agent()
    assert not torch.equal(loaded.actor.head.weight, source.actor.head.weight)
    loaded.load_policy_state(state)
    for mine, theirs in zip(loaded.actor.parameters(), source.actor.parameters(), strict=True):
        assert torch.equal(mine, theirs)


@pytest.mark.parametrize("when", ["per_cycle", "per_update"])
def test_targets_step_after_every_update_or_once_a_cycle(when):
    torch.manual_seed(0)
    config = DDPGConfig(target_update=when)
    model = DDPGAgent(OBS, GOAL, ACTION, NetworkConfig(hidden=[16, 16]), config)
    target = [p.clone() for p in model.critic_target.parameters()]
    model.update(batch())
    moved = not all(
        torch.equal(a, b) for a, b in zip(target, model.critic_target.parameters(), strict=True)
    )
    assert moved == (when == "per_update")
    after_update = [p.clone() for p in model.critic_target.parameters()]
    model.end_cycle()
    moved = not all(
        torch.equal(a, b)
        for a, b in zip(after_update, model.critic_target.parameters(), strict=True)
    )
    assert moved == (when == "per_cycle")


def test_the_action_penalty_reads_the_actions_or_their_pre_activation():
    """An actor whose head answers 3 everywhere: its actions are tanh(3) ~ 0.995, the
    penalty 0.99 on them and 9 on the pre-activation (the authors' code)."""
    losses = {}
    for on in ("action", "pre_activation"):
        torch.manual_seed(0)
        config = DDPGConfig(action_penalty_on=on, actor_lr=1e-12, critic_lr=1e-12)
        model = DDPGAgent(OBS, GOAL, ACTION, NetworkConfig(hidden=[16, 16]), config)
        constant_head(model.actor, 3.0)
        constant_head(model.critic, 0.0)
        losses[on] = model.update(batch())["actor_loss"]
    assert losses["action"] == pytest.approx(np.tanh(3.0) ** 2, rel=1e-5)
    assert losses["pre_activation"] == pytest.approx(9.0, rel=1e-5)

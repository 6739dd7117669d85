"""The policy network's pieces: observation normalization and the behaviour-cloning loss."""

import gymnasium as gym
import numpy as np
import torch

from mani_dock.learning.agent import DockingAgent, RunningNorm


def test_running_norm_equals_the_statistics_of_all_batches():
    norm = RunningNorm(3)
    a, b = torch.randn(50, 3) * 4 + 2, torch.randn(30, 3) + 1
    norm.update(a)
    norm.update(b)
    both = torch.cat([a, b])
    assert torch.allclose(norm.mean, both.mean(0), atol=1e-4)
    assert torch.allclose(norm.var, both.var(0, unbiased=False), rtol=1e-3)
    z = norm(both)
    assert torch.allclose(z.mean(0), torch.zeros(3), atol=1e-3) and z.abs().max() <= norm.clip


def test_behaviour_cloning_loss_pulls_the_policy_to_the_demos():
    torch.manual_seed(0)
    space = gym.spaces.Box(-np.ones(3, np.float32), np.ones(3, np.float32))
    agent = DockingAgent((48, 64), 4, space)
    assert "state_norm.mean" in agent.state_dict()  # the statistics travel with the weights
    obs = {
        "rgb": torch.randint(0, 255, (16, 48, 64, 3), dtype=torch.uint8),
        "state": torch.randn(16, 4),
    }
    target = torch.tensor([[0.5, -0.3, 0.1]]).expand(16, 3)
    opt = torch.optim.Adam(agent.parameters(), lr=3e-3)
    first = agent.bc_loss(obs, target).item()
    for _ in range(50):
        loss = agent.bc_loss(obs, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.1 * first
    mean = agent.act(obs, deterministic=True)[0]
    assert torch.allclose(mean, target, atol=0.1)

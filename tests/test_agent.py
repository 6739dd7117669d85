"""The policy network's pieces: observation normalization and the behaviour-cloning loss."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from mani_dock.learning.agent import DockingAgent, RunningNorm, proximity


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


def test_proximity_is_zero_beyond_the_near_range_and_one_at_the_scanner():
    ranges = torch.tensor([[0.0, 0.75, 1.5, 8.0]])
    assert torch.allclose(proximity(ranges, 1.5), torch.tensor([[1.0, 0.5, 0.0, 0.0]]))


def test_the_proximity_branch_reads_the_laser_columns_of_the_flat_state():
    from mani_dock.learning.envs import EnvConfig, detection_columns, laser_columns, make_dock_env

    env = make_dock_env(EnvConfig(num_envs=1, detection_memory=True))
    try:
        obs, _ = env.reset(seed=5)
        start, stop = laser_columns()
        ranges = env.unwrapped.lidar_ranges()  # the same scene, only the laser rendered
        assert torch.allclose(obs["state"][:, start:stop], ranges, atol=1e-4)
        assert obs["state"].shape[1] == stop + 12  # then detection and its memory
        assert detection_columns() == (stop, stop + 6)  # what PPO's learning log reads
        found = 0
        for seed in range(5, 15):  # starts with the pattern in view and out of it
            obs, _ = env.reset(seed=seed)
            seen = env.unwrapped.detect_pattern().to_vector(128, 96)
            assert torch.allclose(obs["state"][:, stop : stop + 6], seen, atol=1e-5)
            found += int(seen[0, 0])
        assert 0 < found < 10
    finally:
        env.close()

    torch.manual_seed(0)
    space = gym.spaces.Box(-np.ones(2, np.float32), np.ones(2, np.float32))
    with pytest.raises(ValueError, match="laser"):
        DockingAgent((48, 64), stop + 12, space, near_range_m=1.5)
    agent = DockingAgent((48, 64), stop + 12, space, near_range_m=1.5, laser=(start, stop))
    nn.init.normal_(agent.actor.weight)  # a fresh actor is all but constant
    obs = {"rgb": torch.zeros(2, 48, 64, 3, dtype=torch.uint8), "state": torch.zeros(2, stop + 12)}
    obs["state"][:, start:stop] = 8.0
    obs["state"][1, start + 45] = 0.4  # an obstacle straight ahead of the second robot
    # the standardization is reset, so only the proximity branch tells the two apart
    with torch.no_grad():
        agent.state_mlp[0].weight.zero_()
        mean = agent.act(obs, deterministic=True)[0]
    assert not torch.allclose(mean[0], mean[1], atol=1e-3)


def test_sampled_actions_are_sent_clipped_and_kept_for_their_log_prob():
    low, high = np.array([-0.5, -1.5, -0.35], np.float32), np.array([0.5, 1.5, 1.1], np.float32)
    agent = DockingAgent((48, 64), 4, gym.spaces.Box(low, high))
    with torch.no_grad():
        agent.log_std.fill_(2.0)  # wide: many samples fall outside the box
    obs = {"rgb": torch.zeros(256, 48, 64, 3, dtype=torch.uint8), "state": torch.zeros(256, 4)}
    with torch.no_grad():
        action, logp, _, _ = agent.act(obs)
        sent = agent.env_action(action)
        again = agent.act(obs, action=action)[1]
    assert (action > torch.as_tensor(high)).any()  # the sample itself is not clipped
    assert torch.allclose(sent.amin(0), torch.as_tensor(low), atol=1e-6)  # reaches the bounds
    assert torch.allclose(sent.amax(0), torch.as_tensor(high), atol=1e-6)
    inside = ((action >= torch.as_tensor(low)) & (action <= torch.as_tensor(high))).all(1)
    assert torch.equal(sent[inside], action[inside])
    assert torch.allclose(again, logp)
    discrete = DockingAgent((48, 64), 4, gym.spaces.MultiDiscrete([3, 3, 3]))
    index = torch.tensor([[2, 0, 1]])
    assert torch.equal(discrete.env_action(index), index)


def test_a_privileged_critic_reads_the_pose_and_the_actor_never_does():
    space = gym.spaces.Box(-np.ones(3, np.float32), np.ones(3, np.float32))
    agent = DockingAgent((48, 64), 4, space, privileged_dim=4)
    obs = {"rgb": torch.zeros(2, 48, 64, 3, dtype=torch.uint8), "state": torch.zeros(2, 4)}
    near = {**obs, "privileged": torch.tensor([[0.3, 0.0, 1.0, 0.0]] * 2)}
    far = {**obs, "privileged": torch.tensor([[3.0, 1.0, 0.7, 0.7]] * 2)}
    with torch.no_grad():
        assert not torch.allclose(agent.value(near), agent.value(far))
        a_near, logp_near, _, v_near = agent.act(near, deterministic=True)
        a_far, logp_far, _, _ = agent.act(far, deterministic=True)
        a_alone, _, _, v_alone = agent.act(obs, deterministic=True)  # deployed: sensors only
    assert torch.equal(a_near, a_far) and torch.equal(a_near, a_alone)
    assert torch.equal(logp_near, logp_far) and v_alone is None
    assert torch.allclose(v_near, agent.value(near))
    with pytest.raises(KeyError, match="privileged"):
        agent.value(obs)
    agent.update_norms({"state": torch.randn(8, 4), "privileged": 5 + torch.randn(8, 4)})
    assert agent.privileged_norm.mean.min() > 3  # its statistics merge as the state's do
    assert "privileged_norm.mean" in agent.state_dict()
    assert not hasattr(DockingAgent((48, 64), 4, space), "privileged_mlp")  # off by default

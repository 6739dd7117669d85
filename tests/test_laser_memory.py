"""The laser memory: scan geometry, sectors around the base, the ring of scans, and the env's
observation of an obstacle the front scanner has lost sight of."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

import mani_dock  # noqa: F401
from mani_dock.learning.agent import DockingAgent
from mani_dock.task.laser_memory import LaserMemory, scan_points, sector_ranges


def test_scan_points_put_each_return_where_its_beam_points():
    angles = torch.tensor([-math.pi / 2, 0.0, math.pi / 2])
    pose = torch.tensor([[1.0, 2.0, math.pi / 2]])  # facing +y
    xy = scan_points(torch.tensor([[1.0, 2.0, 3.0]]), angles, pose)
    assert torch.allclose(xy[0], torch.tensor([[2.0, 2.0], [1.0, 4.0], [-2.0, 2.0]]), atol=1e-6)


def test_sectors_start_behind_and_turn_left():
    base = torch.tensor([[0.0, 0.0, 0.0]])
    points = torch.tensor([[[-1.0, 0.0], [0.0, 0.5], [0.7, 0.0], [0.0, -0.3], [0.0, 0.2]]])
    valid = torch.tensor([[True, True, True, True, False]])
    out = sector_ranges(points, valid, base, sectors=4, reach=2.0)[0]
    # behind, right, ahead, left (counter-clockwise); the invalid point on the left is ignored
    assert torch.allclose(out, torch.tensor([1.0, 0.3, 0.7, 0.5]))
    turned = sector_ranges(points, valid, torch.tensor([[0.0, 0.0, math.pi]]), 4, 2.0)[0]
    assert torch.allclose(turned, torch.tensor([0.7, 0.5, 1.0, 0.3]))
    far = sector_ranges(points * 10, valid, base, 4, 2.0)[0]
    assert torch.allclose(far, torch.full((4,), 2.0))  # nothing within reach


def test_memory_keeps_horizon_scans_one_per_step():
    angles = torch.tensor([0.0])
    memory = LaserMemory(1, angles, max_range=8.0, horizon=3, sectors=4, reach=2.0)
    memory.reset(torch.tensor([0]))
    here = torch.tensor([[0.0, 0.0, 0.0]])
    memory.update(torch.tensor([[0.5]]), here, torch.tensor([0]))  # something 0.5 m ahead
    memory.update(torch.tensor([[0.5]]), here, torch.tensor([0]))  # the same step again
    for step in (1, 2):
        memory.update(torch.tensor([[8.0]]), here, torch.tensor([step]))  # no return
    turned = torch.tensor([[0.0, 0.0, math.pi]])  # now it is behind the robot
    assert memory.features(turned)[0].tolist() == [0.5, 2.0, 2.0, 2.0]
    memory.update(torch.tensor([[8.0]]), here, torch.tensor([3]))  # step 0 leaves the ring
    assert memory.features(turned)[0].tolist() == [2.0] * 4
    memory.update(torch.tensor([[0.5]]), here, torch.tensor([4]))
    memory.reset(torch.tensor([0]))
    assert memory.features(here)[0].tolist() == [2.0] * 4
    with pytest.raises(ValueError, match="horizon"):
        LaserMemory(1, angles, 8.0, horizon=0)


def test_the_env_remembers_an_obstacle_its_laser_no_longer_sees():
    env = gym.make("MobileDock-v1", obs_mode="rgb", obstacles=2, furniture=0, laser_memory=True)
    try:
        obs, _ = env.reset(seed=100042)  # an obstacle 0.4 m ahead, left
        first = obs["extra"]["laser_memory"][0]
        assert first.shape == (24,) and first.min() < 0.7
        for _ in range(15):  # turn right on the spot, about 160 degrees
            obs, *_ = env.step(torch.tensor([[0.0, -1.8, 0.2]]))
        memory = obs["extra"]["laser_memory"][0]
        # still remembered, in the back half (sectors 6..17 are the front one), and nearer than
        # anything the front scanner sees now
        assert memory.min() < 0.7 and int(memory.argmin()) not in range(6, 18)
        assert obs["extra"]["lidar"].min() > memory.min() + 0.2
    finally:
        env.close()


def test_the_proximity_branch_reads_the_memory_columns_of_the_flat_state():
    from mani_dock.learning.envs import (
        EnvConfig,
        laser_columns,
        laser_memory_columns,
        make_dock_env,
    )

    env = make_dock_env(EnvConfig(num_envs=1, detection_memory=True, laser_memory=True))
    try:
        obs, _ = env.reset(seed=5)
        dim = obs["state"].shape[1]
        start, stop = laser_memory_columns(dim)
        extra = env.unwrapped.get_obs()["extra"]["laser_memory"]
        assert torch.allclose(obs["state"][:, start:stop], extra)
        assert dim == laser_columns()[1] + 12 + 24  # laser, detection, its memory, then this
    finally:
        env.close()

    torch.manual_seed(0)
    space = gym.spaces.Box(-np.ones(2, np.float32), np.ones(2, np.float32))
    with pytest.raises(ValueError, match="near_range_m"):
        DockingAgent((48, 64), dim, space, laser=laser_columns(), laser_memory=(start, stop))
    agent = DockingAgent(
        (48, 64), dim, space, near_range_m=1.5, laser=laser_columns(), laser_memory=(start, stop)
    )
    assert agent.near_mlp[0].in_features == 90 + 24
    nn.init.normal_(agent.actor.weight)
    obs = {"rgb": torch.zeros(2, 48, 64, 3, dtype=torch.uint8), "state": torch.full((2, dim), 8.0)}
    obs["state"][1, start + 6] = 0.4  # an obstacle beside the second robot, unseen by the laser
    with torch.no_grad():
        agent.state_mlp[0].weight.zero_()
        mean = agent.act(obs, deterministic=True)[0]
    assert not torch.allclose(mean[0], mean[1], atol=1e-3)


def test_laser_memory_from_recording_to_bc_to_evaluation(tmp_path, ppo_args):
    from mani_dock import bc, evaluate
    from mani_dock.expert import Args as ExpertArgs
    from mani_dock.expert import main as expert_main
    from mani_dock.learning.demos import load_demos
    from mani_dock.ppo import main as ppo_main

    demos = tmp_path / "demos.npz"
    common = dict(episodes=1, seed=4, obstacles=1, furniture=0, control_mode="pd_base_vel_tilt_pos")
    expert_main(ExpertArgs(**common, record=demos, laser_memory=True, clearance=0.15))
    meta = load_demos(demos)["meta"]
    assert meta["laser_memory"] is True and meta["clearance"] == 0.15
    with pytest.raises(SystemExit, match="needs --record"):
        expert_main(ExpertArgs(**common, laser_memory=True))
    with pytest.raises(SystemExit, match="--clearance"):
        expert_main(ExpertArgs(**common, clearance=-0.1))

    runs = dict(demos=demos, runs_dir=tmp_path, epochs=1, batch_size=32, device="cpu")
    with pytest.raises(SystemExit, match="needs --near-range-m"):
        bc.main(bc.Args(**runs, exp_name="plain"))
    assert not (tmp_path / "plain").exists()
    bc.main(bc.Args(**runs, exp_name="bc", near_range_m=1.5, near_weight=3.0))
    policy = tmp_path / "bc" / "policy.pt"
    agent = torch.load(policy, weights_only=True)["agent"]
    assert agent["near_mlp.0.weight"].shape[1] == 90 + 24  # the laser and its memory

    # evaluation builds the env the policy was trained on, memory included
    summary = evaluate.main(
        evaluate.Args(checkpoint=policy, episodes=1, seed=7, time_limit_s=1.0, out=tmp_path / "e")
    )
    assert summary["episodes"] == 1
    tiny = dict(exp_name="ft", total_timesteps=16, eval_every=0, near_range_m=1.5)
    with pytest.raises(SystemExit, match="made with"):
        ppo_main(ppo_args(tmp_path, **tiny, init_from=policy))  # a run without the memory
    with pytest.raises(SystemExit, match="needs --near-range-m"):
        ppo_main(ppo_args(tmp_path, **{**tiny, "near_range_m": 0.0}, laser_memory=True))
    with pytest.raises(SystemExit, match="laser_memory: True != False"):
        ppo_main(ppo_args(tmp_path, **tiny, bc_demos=(demos,), bc_coef=0.5))

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from mani_dock.task.geometry import world_to_robot, wrap_angle
from mani_dock.task.odometry import WheelOdometry, check_noise, compose, integrate_velocity


def test_integrating_velocities_drives_lines_and_arcs():
    start = torch.tensor([[1.0, 2.0, math.pi / 2]])
    line = integrate_velocity(start, torch.tensor([[0.5, 0.0, 0.0]]), 2.0)
    assert torch.allclose(line, torch.tensor([[1.0, 3.0, math.pi / 2]]), atol=1e-6)
    sideways = integrate_velocity(start, torch.tensor([[0.0, 0.5, 0.0]]), 2.0)
    assert torch.allclose(sideways, torch.tensor([[0.0, 2.0, math.pi / 2]]), atol=1e-6)
    # a quarter circle of radius 1 in small steps ends at (1, 1), facing +y
    pose = torch.zeros(1, 3)
    for _ in range(1000):
        pose = integrate_velocity(pose, torch.tensor([[math.pi / 2, 0.0, math.pi / 2]]), 0.001)
    assert torch.allclose(pose, torch.tensor([[1.0, 1.0, math.pi / 2]]), atol=1e-3)


def test_compose_mounts_a_frame_on_a_body():
    body = torch.tensor([[1.0, 0.0, math.pi / 2]])
    assert torch.allclose(
        compose(body, torch.tensor([0.255, 0.0, 0.0])),
        torch.tensor([[1.0, 0.255, math.pi / 2]]),
        atol=1e-6,
    )


def test_noise_scales_distance_and_turn_and_is_seeded():
    odometry = WheelOdometry(3, "cpu", noise=(0.02, 0.02))
    torch.manual_seed(0)
    odometry.reset(torch.arange(3))
    scales = odometry.scale.clone()
    assert not torch.allclose(scales, torch.ones(3, 2))
    for _ in range(10):
        odometry.update(torch.tensor([[1.0, 0.0, 0.0]]).expand(3, 3), 0.1)
    assert torch.allclose(odometry.pose[:, 0], scales[:, 0], atol=1e-5)  # 1 m read as 1 + e
    torch.manual_seed(0)
    odometry.reset(torch.arange(3))
    assert torch.equal(odometry.scale, scales)
    with pytest.raises(ValueError, match="odometry_noise"):
        check_noise((0.02, math.nan))
    with pytest.raises(ValueError, match="odometry_noise"):
        check_noise(0.02)


def _drive(env, seed, steps=150):
    """A wandering drive: the true pose relative to the start, the odometry pose, and the
    length of the path driven."""
    env.reset(seed=seed)
    u = env.unwrapped
    start = u.agent.base_pose_2d.clone()
    path, last = 0.0, start[0, :2].clone()
    for i in range(steps):
        # loops of about 0.7 m radius, turning harder and softer
        env.step(np.array([0.4, 0.6 + 0.5 * math.sin(i / 8), 0.0], np.float32))
        here = u.agent.base_pose_2d[0, :2]
        path, last = path + float(torch.linalg.norm(here - last)), here.clone()
    true = u.agent.base_pose_2d
    rel = torch.cat([world_to_robot(true[:, :2], start), wrap_angle(true[:, 2:] - start[:, 2:])], 1)
    return rel[0], u.odometry_pose[0].clone(), path


def test_odometry_tracks_the_true_pose_without_noise_and_drifts_seeded_with_it():
    # room to drive loops in, away from the walls and the station
    common = dict(
        obs_mode="rgb", furniture=0, detector="none", reward_mode="sparse", start_distance=(3, 4)
    )
    env = gym.make("MobileDock-v1", **common)
    true, odom, path = _drive(env, seed=3)
    env.close()
    assert path > 5.5  # 15 s at 0.4 m/s: nothing stopped it
    assert torch.linalg.norm(true[:2] - odom[:2]) < 0.1
    assert abs(float(wrap_angle(true[2] - odom[2]))) < math.radians(2)
    noisy = gym.make("MobileDock-v1", odometry_noise=(0.05, 0.05), **common)
    true_a, odom_a, _ = _drive(noisy, seed=3)
    true_b, odom_b, _ = _drive(noisy, seed=3)
    noisy.close()
    assert torch.allclose(true_a, true, atol=1e-4)  # the noise changes no task
    assert torch.equal(odom_a, odom_b)
    assert torch.linalg.norm(odom_a[:2] - odom[:2]) > 0.05

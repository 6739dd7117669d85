"""Wheel odometry: the base's pose as the robot itself estimates it, integrated from the
velocities its wheels measure, in the odometry frame (the episode's start pose is its origin).

A real base drifts: a wheel radius or a track width a little off turns every metre driven and
every radian turned into a slightly wrong one. `odometry_noise = (per_m, per_rad)` draws, per
episode, a distance scale error ~ N(0, per_m) (metres wrong per metre driven) and a turn scale
error ~ N(0, per_rad) (radians wrong per radian turned); (0, 0) integrates exactly.
"""

from __future__ import annotations

import math

import torch

from mani_dock.task.geometry import wrap_angle


def integrate_velocity(pose: torch.Tensor, velocity: torch.Tensor, dt: float) -> torch.Tensor:
    """(N, 3) the pose (N, 3: x, y, yaw) after `dt` s at `velocity` (N, 3: forward and
    leftward speed in the base frame, yaw rate), the heading turned first: exact for the
    physics' semi-implicit step, whose velocities are those the step moved with."""
    yaw = wrap_angle(pose[:, 2] + velocity[:, 2] * dt)
    c, s = torch.cos(yaw), torch.sin(yaw)
    forward, left = velocity[:, 0] * dt, velocity[:, 1] * dt
    return torch.stack(
        [pose[:, 0] + c * forward - s * left, pose[:, 1] + s * forward + c * left, yaw], 1
    )


def compose(pose: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
    """(N, 3) the pose of a frame mounted at `offset` (N, 3 or 3: x, y, yaw in the frame of
    `pose`) on a body at `pose` (N, 3)."""
    offset = offset.expand_as(pose)
    c, s = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
    return torch.stack(
        [
            pose[:, 0] + c * offset[:, 0] - s * offset[:, 1],
            pose[:, 1] + s * offset[:, 0] + c * offset[:, 1],
            wrap_angle(pose[:, 2] + offset[:, 2]),
        ],
        1,
    )


def check_noise(noise) -> tuple[float, float]:
    """`odometry_noise` as a (per_m, per_rad) pair of finite, non-negative floats."""
    try:
        per_m, per_rad = (float(v) for v in noise)
    except (TypeError, ValueError):
        raise ValueError(f"odometry_noise must be a (per_m, per_rad) pair, got {noise!r}") from None
    if not all(math.isfinite(v) and v >= 0 for v in (per_m, per_rad)):
        raise ValueError(f"odometry_noise must be finite and >= 0, got {(per_m, per_rad)}")
    return per_m, per_rad


class WheelOdometry:
    """Batched odometry of N bases: `pose` (N, 3) in each env's odometry frame."""

    def __init__(self, num_envs: int, device, noise: tuple[float, float] = (0.0, 0.0)):
        self.noise = check_noise(noise)
        self.pose = torch.zeros(num_envs, 3, device=device)
        # per env: 1 + the scale errors of distance and of turn, drawn at each reset
        self.scale = torch.ones(num_envs, 2, device=device)

    def reset(self, env_idx: torch.Tensor) -> None:
        """Start these envs' odometry at the origin, with new scale errors drawn from torch's
        (seeded) generator when there is noise."""
        self.pose[env_idx] = 0.0
        if any(self.noise):
            sd = torch.tensor(self.noise, device=self.pose.device)
            self.scale[env_idx] = 1 + sd * torch.randn(len(env_idx), 2, device=self.pose.device)

    def update(self, velocity: torch.Tensor, dt: float) -> None:
        """Integrate the measured base velocities (N, 3: forward, leftward, yaw rate) over `dt`
        seconds."""
        scale = self.scale[:, [0, 0, 1]]
        self.pose = integrate_velocity(self.pose, velocity * scale, dt)

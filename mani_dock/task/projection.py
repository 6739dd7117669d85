"""Pinhole projection of the pattern into the head camera, and Max_a: the pattern's image area
when the robot is docked, derived from the camera model (not measured)."""

from __future__ import annotations

import math

import numpy as np
import torch

from mani_dock.task.robot import Giraff
from mani_dock.task.scene import PatternSpec, StationSpec
from mani_dock.task.sensors import HeadCameraSpec


def project_points(
    points_world: torch.Tensor, cam_to_world: torch.Tensor, focal: float, width: int, height: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, K, 3) world points -> (N, K, 2) pixel coordinates and (N, K) depths, for cameras
    (N, 4, 4) in SAPIEN's convention (x forward, y left, z up)."""
    rot, pos = cam_to_world[:, :3, :3], cam_to_world[:, :3, 3]
    local = torch.einsum("nji,nkj->nki", rot, points_world - pos[:, None])
    depth = local[..., 0]
    safe = depth.clamp_min(1e-6)
    u = width / 2 - focal * local[..., 1] / safe
    v = height / 2 - focal * local[..., 2] / safe
    return torch.stack([u, v], -1), depth


def pattern_corners(pattern: PatternSpec, station: StationSpec) -> torch.Tensor:
    """(4, 3) world corners of the pattern board (station at the origin, facing -x)."""
    x = station.pattern_x
    hw, hh = pattern.board_width / 2, pattern.board_height / 2
    z = pattern.centre_height
    return torch.tensor([[x, -hw, z - hh], [x, hw, z - hh], [x, hw, z + hh], [x, -hw, z + hh]])


def corners_box(uv: torch.Tensor, depth: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """(N, 4) image-clipped boxes around projected corners (zero where behind the camera)."""
    lo = uv.min(1).values.clamp(min=torch.zeros(2), max=torch.tensor([width, height]))
    hi = uv.max(1).values.clamp(min=torch.zeros(2), max=torch.tensor([width, height]))
    box = torch.cat([lo, hi], 1)
    return box * (depth > 0).all(1, keepdim=True)


def head_camera_pose(base_xy, base_yaw: float, tilt: float) -> torch.Tensor:
    """(4, 4) camera-to-world of the head camera, from the robot's kinematics."""
    c, s = math.cos(tilt), math.sin(tilt)
    tilt_rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    cy, sy = math.cos(base_yaw), math.sin(base_yaw)
    yaw_rot = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    head = np.array([base_xy[0], base_xy[1], Giraff.head_joint_height])
    pose = np.eye(4)
    pose[:3, :3] = yaw_rot @ tilt_rot
    pose[:3, 3] = head + yaw_rot @ tilt_rot @ np.array(Giraff.head_camera_offset)
    return torch.tensor(pose, dtype=torch.float32)


def docked_view(
    camera: HeadCameraSpec, pattern: PatternSpec, station: StationSpec
) -> tuple[float, float, torch.Tensor]:
    """The docked robot's best view of the pattern: (tilt that centres it, area in pixels, box).

    This area is Max_a of the paper's reward: the largest the pattern appears while docked.
    """
    base_x = station.dock_x - Giraff.base_radius
    target = np.array([station.pattern_x, 0.0, pattern.centre_height])
    tilt = 0.5
    for _ in range(20):  # the camera sits off the tilt axis: iterate to a fixed point
        cam = head_camera_pose((base_x, 0.0), 0.0, tilt)[:3, 3].numpy()
        tilt = math.atan2(cam[2] - target[2], target[0] - cam[0])
    tilt = float(np.clip(tilt, *Giraff.tilt_limits))
    pose = head_camera_pose((base_x, 0.0), 0.0, tilt)[None]
    uv, depth = project_points(
        pattern_corners(pattern, station)[None], pose, camera.focal_px, camera.width, camera.height
    )
    box = corners_box(uv, depth, camera.width, camera.height)[0]
    area = float((box[2] - box[0]) * (box[3] - box[1]))
    return tilt, area, box

"""The robot's sensors: the tilting RGB head camera and a 2D laser scanner.

ManiSkill has no laser sensor and the GPU physics has no ray casts, so the scanner is a fan of
one-pixel-high depth cameras (each under 180 degrees, as a pinhole camera must be) whose
per-pixel distances are pooled into evenly spaced beams: each reads the nearest return in its
sector, so a thin chair leg between two beam rays still shows. It renders on both backends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils.structs import Link, Pose

from mani_dock.task.geometry import wrap_angle

HEAD_CAMERA_UID = "head_camera"
LIDAR_UID_PREFIX = "lidar_"
MAX_DEGREES_PER_LIDAR_CAMERA = 120.0  # pinhole distortion grows fast beyond this


@dataclass(frozen=True)
class HeadCameraSpec:
    """The RGB camera on the head. `fov_deg` is horizontal, as camera datasheets give it."""

    width: int = 128
    height: int = 96
    fov_deg: float = 60.0
    near: float = 0.01
    far: float = 20.0

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera size must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fov_deg < 170.0:
            raise ValueError(f"camera_fov_deg must be in (0, 170), got {self.fov_deg}")

    @property
    def fovy(self) -> float:
        """Vertical field of view in rad (what ManiSkill's CameraConfig takes)."""
        half = math.radians(self.fov_deg) / 2
        return 2 * math.atan(math.tan(half) * self.height / self.width)

    @property
    def focal_px(self) -> float:
        return (self.width / 2) / math.tan(math.radians(self.fov_deg) / 2)

    def config(self, mount: Link) -> CameraConfig:
        return CameraConfig(
            uid=HEAD_CAMERA_UID,
            pose=Pose.create_from_pq([0, 0, 0], [1, 0, 0, 0]),
            width=self.width,
            height=self.height,
            fov=self.fovy,
            near=self.near,
            far=self.far,
            mount=mount,
        )


@dataclass(frozen=True)
class LidarSpec:
    """A planar laser scanner. Beam 0 points at -fov/2 (to the right), angles grow to the left,
    as in a ROS LaserScan."""

    beams: int = 90
    fov_deg: float = 180.0
    max_range: float = 8.0
    min_range: float = 0.05

    def __post_init__(self):
        if self.beams < 2:
            raise ValueError(f"lidar_beams must be >= 2, got {self.beams}")
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"lidar_fov_deg must be in (0, 360], got {self.fov_deg}")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(
                f"lidar ranges need 0 <= min_range < max_range, got {self.min_range}, "
                f"{self.max_range}"
            )

    @property
    def num_cameras(self) -> int:
        return math.ceil(self.fov_deg / MAX_DEGREES_PER_LIDAR_CAMERA - 1e-9)

    @property
    def camera_fov(self) -> float:
        return math.radians(self.fov_deg) / self.num_cameras

    @property
    def pixels_per_camera(self) -> int:
        # several pixels per beam, so each beam's sector holds a few rays
        return max(64, 4 * math.ceil(self.beams / self.num_cameras))

    @property
    def focal_px(self) -> float:
        return (self.pixels_per_camera / 2) / math.tan(self.camera_fov / 2)

    def beam_angles(self) -> np.ndarray:
        """(beams,) beam angles in rad in the laser frame (x forward, y left)."""
        half = math.radians(self.fov_deg) / 2
        if self.fov_deg >= 360.0:
            return -math.pi + 2 * math.pi * np.arange(self.beams) / self.beams
        return np.linspace(-half, half, self.beams)

    def beam_spacing(self) -> float:
        """Angle in rad between neighbouring beams."""
        if self.fov_deg >= 360.0:
            return 2 * math.pi / self.beams
        return math.radians(self.fov_deg) / (self.beams - 1)

    def pixel_angles(self) -> np.ndarray:
        """(cameras, W) angle in rad of each strip pixel's ray in the laser frame."""
        u = np.arange(self.pixels_per_camera) + 0.5
        local = -np.arctan((u - self.pixels_per_camera / 2) / self.focal_px)
        return self.camera_yaws()[:, None] + local[None, :]

    def camera_yaws(self) -> np.ndarray:
        half = math.radians(self.fov_deg) / 2
        return -half + (np.arange(self.num_cameras) + 0.5) * self.camera_fov

    def configs(self, mount: Link) -> list[CameraConfig]:
        width = self.pixels_per_camera
        intrinsic = np.array(
            [[self.focal_px, 0.0, width / 2], [0.0, self.focal_px, 0.5], [0.0, 0.0, 1.0]]
        )
        return [
            CameraConfig(
                uid=f"{LIDAR_UID_PREFIX}{k}",
                pose=Pose.create_from_pq([0, 0, 0], [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]),
                width=width,
                height=1,
                intrinsic=intrinsic,
                near=0.01,
                far=self.max_range + 1.0,
                mount=mount,
            )
            for k, yaw in enumerate(self.camera_yaws())
        ]


def _no_return_as_max(pixel_ranges: torch.Tensor, min_range: float, max_range: float):
    """Pixels that hit nothing (0) or lie outside the laser's range read `max_range`."""
    valid = (pixel_ranges >= min_range) & (pixel_ranges <= max_range)
    return torch.where(valid, pixel_ranges, torch.full_like(pixel_ranges, max_range))


def beam_sector_pixels(spec: LidarSpec) -> np.ndarray:
    """(beams, K) flat pixel indices (camera * W + u) of the pixels whose rays fall in each
    beam's sector (within half a beam spacing of its ray), padded by repeating one of them.

    Every beam gets at least the pixel nearest its ray, however few pixels there are.
    """
    angles = spec.beam_angles()
    flat_angles = spec.pixel_angles().reshape(-1)
    offset = flat_angles[None, :] - angles[:, None]
    if spec.fov_deg >= 360.0:
        offset = wrap_angle(offset)
    in_sector = np.abs(offset) <= spec.beam_spacing() / 2
    in_sector[np.arange(len(angles)), np.abs(offset).argmin(1)] = True
    width = int(in_sector.sum(1).max())
    sectors = np.empty((len(angles), width), dtype=np.int64)
    for beam, row in enumerate(in_sector):
        members = np.flatnonzero(row)
        sectors[beam] = np.concatenate([members, np.full(width - len(members), members[0])])
    return sectors


def pool_beams(
    pixel_ranges: torch.Tensor, sectors: torch.Tensor, min_range: float, max_range: float
) -> torch.Tensor:
    """(N, cameras, W) per-pixel distances -> (N, beams): the nearest return in each beam's
    sector (`sectors` from `beam_sector_pixels`). No return or beyond range reads `max_range`."""
    pixel_ranges = _no_return_as_max(pixel_ranges, min_range, max_range)
    return pixel_ranges.flatten(1)[:, sectors].amin(-1).clamp(min_range, max_range)


def strip_ranges(position_mm: torch.Tensor) -> torch.Tensor:
    """(..., W, 3) camera-frame hit points in millimetres -> (..., W) distances in metres.
    A pixel that hit nothing reads 0."""
    return torch.linalg.norm(position_mm.float(), dim=-1) / 1000.0

"""What the front laser saw in the last seconds, read all round the base.

The Giraff's scanner sits on the front edge of the base and sees 180 degrees ahead: an obstacle
the robot is passing leaves its field while it is still beside the base, and a turn towards it
then hits it unseen (every crash of the cloned policies with obstacles was such a side contact).
A local costmap, as a navigation stack keeps one, remembers it: the returns of the last
`horizon` scans are kept where odometry placed them, and are read as the nearest remembered
return in each of `sectors` sectors around the base centre.
"""

from __future__ import annotations

import math

import torch

HORIZON = 30  # scans kept: 3 s at 10 Hz, about 1.2 m of driving at cruise speed
SECTORS = 24  # 15 degrees each, all round the base
REACH_M = 2.0  # what a sector reads when nothing remembered is nearer


def scan_points(
    ranges: torch.Tensor, angles: torch.Tensor, laser_pose: torch.Tensor
) -> torch.Tensor:
    """(N, B, 2) world xy of the end of each beam (N, B) at `angles` (B,) in the laser frame,
    from the scanner's world pose `laser_pose` (N, 3: x, y, yaw)."""
    a = laser_pose[:, 2:3] + angles[None, :]
    return laser_pose[:, None, :2] + ranges[..., None] * torch.stack([a.cos(), a.sin()], -1)


def sector_ranges(
    points: torch.Tensor, valid: torch.Tensor, base_pose: torch.Tensor, sectors: int, reach: float
) -> torch.Tensor:
    """(N, sectors): the distance from the base centre to the nearest valid point (N, P, 2) in
    each of `sectors` equal sectors around the base, sector 0 centred straight behind and
    angles growing to the left (counter-clockwise) as the laser's; `reach` where none is nearer."""
    d = points - base_pose[:, None, :2]
    bearing = torch.atan2(d[..., 1], d[..., 0]) - base_pose[:, 2:3]
    # 0 .. 2 pi from straight behind, so the sector edges do not depend on wrapping
    from_behind = torch.remainder(bearing + math.pi, 2 * math.pi)
    index = (from_behind / (2 * math.pi / sectors)).long().clamp(max=sectors - 1)
    dist = torch.linalg.norm(d, dim=-1).masked_fill(~valid, reach).clamp(max=reach)
    out = torch.full((points.shape[0], sectors), reach, dtype=dist.dtype, device=dist.device)
    return out.scatter_reduce(1, index, dist, reduce="amin")


class LaserMemory:
    """Per env: the returns of the last `horizon` scans in the world frame, in a ring written at
    slot `step % horizon` (so a second observation of the same step changes nothing)."""

    def __init__(
        self,
        num_envs: int,
        angles: torch.Tensor,
        max_range: float,
        horizon: int = HORIZON,
        sectors: int = SECTORS,
        reach: float = REACH_M,
    ):
        if horizon < 1 or sectors < 1 or reach <= 0:
            raise ValueError(
                "laser memory needs horizon >= 1, sectors >= 1 and reach > 0, got "
                f"{horizon}, {sectors}, {reach}"
            )
        self.angles, self.max_range = angles, float(max_range)
        self.horizon, self.sectors, self.reach = horizon, sectors, float(reach)
        beams, device = len(angles), angles.device
        self.points = torch.zeros(num_envs, horizon, beams, 2, device=device)
        self.valid = torch.zeros(num_envs, horizon, beams, dtype=torch.bool, device=device)

    def reset(self, env_idx: torch.Tensor) -> None:
        """Forget everything in these envs (a new episode)."""
        self.valid[env_idx] = False

    def update(self, ranges: torch.Tensor, laser_pose: torch.Tensor, step: torch.Tensor) -> None:
        """Remember this step's scan (N, B) taken from `laser_pose` (N, 3) at `step` (N,)."""
        rows = torch.arange(len(step), device=step.device)
        slot = step.long() % self.horizon
        self.points[rows, slot] = scan_points(ranges, self.angles, laser_pose)
        self.valid[rows, slot] = ranges < self.max_range * 0.999  # no return reads the maximum

    def features(self, base_pose: torch.Tensor) -> torch.Tensor:
        """(N, sectors) nearest remembered return per sector around the base, in metres."""
        n = len(base_pose)
        return sector_ranges(
            self.points.reshape(n, -1, 2),
            self.valid.reshape(n, -1),
            base_pose,
            self.sectors,
            self.reach,
        )

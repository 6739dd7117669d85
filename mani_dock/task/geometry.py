"""Pure, batched 2D geometry of the docking task (torch, any device)."""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
import torch

Angle = TypeVar("Angle", float, np.ndarray, torch.Tensor)


def wrap_angle(angle: Angle) -> Angle:
    """Angle wrapped to [-pi, pi): a float, a numpy array or a tensor (floor modulo in each)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def yaw_to_quat(yaw: torch.Tensor) -> torch.Tensor:
    """(N,) yaw -> (N, 4) wxyz quaternion about +z."""
    zeros = torch.zeros_like(yaw)
    return torch.stack([torch.cos(yaw / 2), zeros, zeros, torch.sin(yaw / 2)], dim=-1)


def point_segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distance from points p (..., 2) to segments a-b (..., 2), broadcasting."""
    ab = b - a
    t = ((p - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-9)
    closest = a + t.clamp(0, 1).unsqueeze(-1) * ab
    return torch.linalg.norm(p - closest, dim=-1)


def dock_errors(
    contacts_xy: torch.Tensor, robot_yaw: torch.Tensor, dock_xy: torch.Tensor, dock_yaw: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Distance (m) from the charging contacts to the docking point and the signed heading error
    (rad) of the robot relative to the docking heading."""
    distance = torch.linalg.norm(contacts_xy - dock_xy, dim=-1)
    heading = wrap_angle(robot_yaw - dock_yaw)
    return distance, heading


def world_to_robot(points_xy: torch.Tensor, robot_pose_2d: torch.Tensor) -> torch.Tensor:
    """Express world points (N, 2) or (N, P, 2) in the robot's frame given its (N, 3) x, y, yaw."""
    pose = robot_pose_2d.reshape(len(robot_pose_2d), *[1] * (points_xy.dim() - 2), 3)
    d = points_xy - pose[..., :2]
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    return torch.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], dim=-1)


def sample_start_poses(
    docked_xy: torch.Tensor,
    room_min: torch.Tensor,
    room_max: torch.Tensor,
    distance: tuple[float, float],
    bearing: tuple[float, float],
    heading: tuple[float, float],
    margin: float,
    tries: int = 32,
    min_distance: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Start poses around the docked pose, inside the room.

    The start lies `distance` m from the docked base centre `docked_xy` (2,), at `bearing` rad off
    the station's normal (-x), and faces the station with a `heading` rad offset; `min_distance`
    (N,) raises each env's lower distance bound (room for its obstacles). Candidates that leave
    less than `margin` to a wall (room bounds (N, 2)) are redrawn; after `tries` the last one is
    pushed inside (nearer, maybe, than `min_distance`). Returns (N, 2) positions and (N,) yaws.
    """
    n, device = room_min.shape[0], room_min.device

    def uniform(lo_hi, *shape):
        lo, hi = lo_hi
        return lo + (hi - lo) * torch.rand(*shape, device=device)

    lo, hi = distance
    if min_distance is not None:
        lo = torch.clamp(min_distance.to(device), min=lo, max=hi)[:, None]
    d = lo + (hi - lo) * torch.rand(n, tries, device=device)
    b = uniform(bearing, n, tries)
    xy = docked_xy + torch.stack([-d * torch.cos(b), d * torch.sin(b)], dim=-1)
    inside = ((xy >= room_min[:, None] + margin) & (xy <= room_max[:, None] - margin)).all(-1)
    # first inside candidate, else the last one
    first = torch.where(
        inside.any(1), inside.float().argmax(1), torch.full((n,), tries - 1, device=device)
    )
    xy = xy[torch.arange(n, device=device), first]
    xy = torch.maximum(torch.minimum(xy, room_max - margin), room_min + margin)
    to_station = docked_xy - xy
    yaw = torch.atan2(to_station[:, 1], to_station[:, 0]) + uniform(heading, n)
    return xy, wrap_angle(yaw)


def obstacle_row_length(radii: torch.Tensor, start_gap: float, end_gap: float, gap: float):
    """(N,) the shortest start-to-docked path that holds a row of obstacles of `radii` (N, K), 0
    for none: `start_gap` from the start's centre to the first one's edge, `gap` between
    neighbours' edges, `end_gap` from the last one's edge to the docked base centre."""
    k = radii.shape[1]
    if k == 0:  # no row: any start will do
        return radii.new_zeros(radii.shape[0])
    return start_gap + end_gap + 2 * radii.sum(1) + gap * (k - 1)


def obstacle_row_offsets(
    path_length: torch.Tensor,
    radii: torch.Tensor,
    start_gap: float,
    end_gap: float,
    gap: float,
    uniform: torch.Tensor,
) -> torch.Tensor:
    """(N, K) distances along the path from the start to the centres of a row of obstacles of
    `radii` (N, K), in order, each keeping the gaps of `obstacle_row_length`; the slack the path
    leaves is shared out among the K + 1 spaces by `uniform` (N, K + 1) draws in (0, 1] (a flat
    Dirichlet), so every layout that fits can be drawn. The path must be long enough."""
    if radii.shape[1] == 0:
        return radii.clone()
    slack = (path_length - obstacle_row_length(radii, start_gap, end_gap, gap)).clamp_min(0)
    share = -torch.log(uniform.clamp_min(1e-12))
    share = share / share.sum(1, keepdim=True)
    spaces = slack[:, None] * share[:, :-1]  # before each obstacle
    widths = 2 * radii + gap
    widths[:, 0] = radii[:, 0] * 2  # no neighbour gap before the first
    ahead = torch.cumsum(spaces + widths, 1) - radii  # centre = far edge - radius
    return start_gap + ahead


def place_clear_of(
    candidates: torch.Tensor,
    radius: torch.Tensor,
    keep_out_points: torch.Tensor,
    keep_out_radii: torch.Tensor,
    segment: tuple[torch.Tensor, torch.Tensor] | None = None,
    segment_clearance: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pick, per env, the first candidate position that keeps clear of everything.

    candidates (N, M, 2); radius (N,) of the object placed; keep_out_points (N, K, 2) with radii
    (N, K) (use radius < 0 for empty slots); segment: endpoints (N, 2) of a corridor that must stay
    free by `segment_clearance` plus the object's radius. Returns (N, 2) positions, (N,) bool
    found (positions of envs without a clear candidate are undefined) and (N,) chosen indices.
    """
    n, m, _ = candidates.shape
    gap = torch.linalg.norm(candidates[:, :, None] - keep_out_points[:, None], dim=-1)
    need = radius[:, None, None] + keep_out_radii[:, None]
    ok = ((gap >= need) | (keep_out_radii[:, None] < 0)).all(-1)
    if segment is not None:
        a, b = segment
        seg = point_segment_distance(candidates, a[:, None], b[:, None])
        ok &= seg >= radius[:, None] + segment_clearance
    found = ok.any(1)
    first = ok.float().argmax(1)
    return candidates[torch.arange(n, device=candidates.device), first], found, first


def nearest_point_on_box(
    points_xy: torch.Tensor, centre_xy: torch.Tensor, yaw: torch.Tensor, half: torch.Tensor
) -> torch.Tensor:
    """(N, 2) the point of each rotated box (centre (N, 2), yaw (N,), half extents (N, 2))
    nearest to `points_xy` (N, 2): the point itself when inside."""
    box = torch.cat([centre_xy, yaw[:, None]], 1)
    local = world_to_robot(points_xy, box).clamp(-half, half)
    c, s = torch.cos(yaw), torch.sin(yaw)
    return centre_xy + torch.stack(
        [c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], 1
    )

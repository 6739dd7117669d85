"""The paper's extrinsic reward (Burgueno-Romero et al., eq. 3), as a pure batched function."""

from __future__ import annotations

import torch


def extrinsic_reward(
    center: torch.Tensor,
    area: torch.Tensor,
    detected: torch.Tensor,
    image_size: tuple[int, int],
    max_area: float,
    max_steps: int,
) -> torch.Tensor:
    """Reward for keeping the pattern centred (er_x, er_y) and large (er_z) in the image.

        er_x = -|Cx - W/2| / (W/4) + 3,  er_y = -|Cy - H/2| / (H/4) + 3,  er_z = 3 A / Max_a
        r = (er_x + er_y + er_z) / (9 Max_s)   where detected,   -1 / Max_s   where not.

    Args:
        center: (N, 2) box centres (Cx, Cy) in pixels.
        area: (N,) box areas in pixels.
        detected: (N,) bool.
        image_size: (W, H) in pixels.
        max_area: Max_a, the pattern's image area when docked.
        max_steps: Max_s, the episode's step limit.

    The paper states the range [2 / (9 Max_s), 1 / Max_s] for a detected pattern. To keep it,
    a centre outside the image is taken at the nearest image border (er_x, er_y stay in [1, 3]),
    and an area beyond Max_a counts as Max_a (er_z stays in [0, 3]), so coming closer than the
    docked view earns nothing more.
    """
    w, h = image_size
    if w <= 0 or h <= 0 or max_area <= 0 or max_steps <= 0:
        raise ValueError(
            f"image_size, max_area and max_steps must be positive, got {image_size}, {max_area}, "
            f"{max_steps}"
        )
    cx = center[:, 0].clamp(0, w)
    cy = center[:, 1].clamp(0, h)
    er_x = -(cx - w / 2).abs() / (w / 4) + 3
    er_y = -(cy - h / 2).abs() / (h / 4) + 3
    er_z = 3 * area.clamp(0, max_area) / max_area
    shaped = (er_x + er_y + er_z) / (9 * max_steps)
    return torch.where(detected, shaped, torch.full_like(shaped, -1.0 / max_steps))


def extrinsic_reward_of_vectors(
    detection: torch.Tensor, image_size: tuple[int, int], max_area: float, max_steps: int
) -> torch.Tensor:
    """`extrinsic_reward` of detections as the observations hold them: (N, 6) rows
    ``[found, cx/W, cy/H, w/W, h/H, score]``."""
    w, h = image_size
    center = detection[:, 1:3] * detection.new_tensor([w, h])
    area = detection[:, 3] * detection[:, 4] * (w * h)
    return extrinsic_reward(center, area, detection[:, 0] > 0.5, image_size, max_area, max_steps)

"""Render the README's picture: a room seen from its corner, and what the robot's head camera
and laser see at the same moment.

    .venv/bin/python scripts/make_readme_images.py [--seed 8] [--out docs/mobiledock.png]
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import tyro

import mani_dock  # noqa: F401


@dataclass
class Args:
    seed: int = 8
    out: Path = Path("docs/mobiledock.png")
    obstacles: int = 1


def lidar_panel(ranges: np.ndarray, angles: np.ndarray, max_range: float, size: int) -> np.ndarray:
    """Top view of one scan, robot at the bottom centre, forward up."""
    img = np.full((size, size, 3), 255, np.uint8)
    scale = (size - 20) / max_range
    origin = np.array([size / 2, size - 10])
    for r in (2, 4, 6, 8):
        cv2.circle(img, tuple(origin.astype(int)), int(r * scale), (225, 225, 225), 1)
    pts = origin + scale * np.stack([-ranges * np.sin(angles), -ranges * np.cos(angles)], 1)
    for p in pts:
        cv2.line(img, tuple(origin.astype(int)), tuple(p.astype(int)), (200, 220, 255), 1)
        cv2.circle(img, tuple(p.astype(int)), 2, (40, 40, 200), -1)
    cv2.circle(img, tuple(origin.astype(int)), 5, (0, 0, 0), -1)
    return img


def main(args: Args) -> None:
    env = gym.make(
        "MobileDock-v1", obs_mode="rgb", render_mode="rgb_array", obstacles=args.obstacles
    )
    obs, _ = env.reset(seed=args.seed)
    room = env.render()[0].cpu().numpy()
    head = obs["sensor_data"]["head_camera"]["rgb"][0].cpu().numpy()
    u = env.unwrapped
    ranges = obs["extra"]["lidar"][0].cpu().numpy()
    head_big = cv2.resize(head, (256, 192), interpolation=cv2.INTER_NEAREST)
    scan = lidar_panel(ranges, u.lidar.beam_angles(), u.lidar.max_range, 192)
    scan = cv2.resize(scan, (256, 192))
    right = np.concatenate([head_big, scan], 0)
    picture = np.concatenate([room, right], 1)
    for text, xy in (
        ("room", (8, 20)),
        ("head camera 128x96", (520, 20)),
        ("laser scan, 180 deg", (520, 212)),
    ):
        cv2.putText(picture, text, xy, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 3)
        cv2.putText(picture, text, xy, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.png")
    cv2.imwrite(str(tmp), picture[..., ::-1])
    os.replace(tmp, args.out)
    print(f"wrote {args.out} ({picture.shape[1]}x{picture.shape[0]})")
    env.close()


if __name__ == "__main__":
    main(tyro.cli(Args))

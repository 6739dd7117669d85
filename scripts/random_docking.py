"""How often an untrained PPO policy docks by chance, by start distance: what sets the start
curriculum's first level (`mani_dock/learning/curriculum.py`).

The untrained DockingAgent's actions are a Gaussian about the centre of the action box (its actor
starts near zero, so tanh(mean) ~ 0) with std = exp(log_std) half-ranges; this draws actions
from that distribution, clipped to the box, in episodes that start straight ahead of the station
(bearing and heading within 5 degrees) at each distance range, and counts dockings and crashes.

    python scripts/random_docking.py                       # 20 episodes of 150 steps per range
    python scripts/random_docking.py --ranges 0.1 0.2 0.2 0.3 0.3 0.5 0.5 0.7 0.7 1.0 \
        --episodes 40 --steps 300 > results/random_docking.jsonl   # training episodes' length
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import tyro

import mani_dock  # noqa: F401  (registers MobileDock-v1)
from mani_dock.learning.agent import DockingAgent


@dataclass
class Args:
    ranges: tuple[float, ...] = (0.3, 0.5, 0.5, 0.7)
    """start distance ranges (m from the docked pose), as pairs: lo hi lo hi ..."""
    episodes: int = 20
    steps: int = 150
    """step limit of each episode"""
    seed: int = 0


def main(args: Args) -> list[dict]:
    if len(args.ranges) % 2 or not args.ranges:
        raise SystemExit(f"--ranges takes pairs of distances, got {args.ranges}")
    if args.episodes < 1 or args.steps < 1:
        raise SystemExit("--episodes and --steps must be positive")
    env = gym.make(
        "MobileDock-v1",
        obs_mode="state",
        reward_mode="sparse",
        detector="none",
        control_mode="pd_base_vel_tilt_pos",
        max_episode_steps=args.steps,
    )
    untrained = DockingAgent((96, 128), 8, env.action_space)
    center, scale = untrained.action_center.numpy(), untrained.action_scale.numpy()
    std = scale * untrained.log_std.exp().detach().numpy()
    low, high = env.action_space.low, env.action_space.high
    rng = np.random.default_rng(args.seed)
    rows = []
    for lo, hi in zip(args.ranges[::2], args.ranges[1::2], strict=True):
        env.unwrapped.set_start_ranges((lo, hi), (-5.0, 5.0), (-5.0, 5.0))
        docked = crashed = 0
        for episode in range(args.episodes):
            env.reset(seed=args.seed + episode)
            for _ in range(args.steps):
                action = np.clip(rng.normal(center, std), low, high)
                _, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            docked += bool(info["success"])
            crashed += bool(info["fail"])
        row = dict(start_distance=[lo, hi], episodes=args.episodes, steps=args.steps)
        row |= dict(docked=docked / args.episodes, crashed=crashed / args.episodes)
        print(json.dumps(row), flush=True)
        rows.append(row)
    env.close()
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    main(tyro.cli(Args))

"""How many steps the scripted expert spends in each phase (search, drive, align, approach), with
and without `--smooth-dock`, on the same noisy tasks: aligning is the turn on the spot at the
staging point that a clone without a map copies badly.

    .venv/bin/python scripts/expert_phases.py --episodes 20 --obstacles 2

Runs `make train`'s recording options (blind search, detours on the left, 0.15 m clearance,
DART noise 0.3) without rendering; prints JSON per variant, last the pair.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import tyro

import mani_dock  # noqa: F401  (registers MobileDock-v1)
from mani_dock.expert import DockingExpert, perturb


@dataclass
class Args:
    episodes: int = 20
    obstacles: int = 2
    seed: int = 20000
    action_noise: float = 0.3


def tally(args: Args, smooth_dock: bool) -> dict:
    env = gym.make(
        "MobileDock-v1",
        obs_mode="state",
        detector="none",
        reward_mode="sparse",
        obstacles=args.obstacles,
        control_mode="pd_base_vel_tilt_pos",
    )
    u = env.unwrapped
    expert = DockingExpert(
        u, blind_search=True, detour_left=True, clearance=0.15, smooth_dock=smooth_dock
    )
    space = u.single_action_space
    low, high = space.low.reshape(-1), space.high.reshape(-1)
    phases: Counter = Counter()
    docked = crashed = 0
    for i in range(args.episodes):
        rng = np.random.default_rng(args.seed + i)
        env.reset(seed=args.seed + i)
        expert.reset()
        while True:
            action = expert.act()
            phases[expert.phase] += 1
            _, _, terminated, truncated, info = env.step(
                perturb(action, low, high, args.action_noise, rng)
            )
            if bool(terminated) or bool(truncated):
                break
        docked += bool(info["success"])
        crashed += bool(info["fail"])
    env.close()
    result = dict(smooth_dock=smooth_dock, docked=docked, crashed=crashed, steps=dict(phases))
    print(json.dumps(result), flush=True)
    return result


def main(args: Args) -> dict:
    if args.episodes <= 0:
        raise SystemExit(f"--episodes must be positive, got {args.episodes}")
    pair = dict(
        episodes=args.episodes,
        obstacles=args.obstacles,
        seed=args.seed,
        staging_point=tally(args, False),
        smooth_dock=tally(args, True),
    )
    print(json.dumps(pair))
    return pair


if __name__ == "__main__":
    main(tyro.cli(Args))

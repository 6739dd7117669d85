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
from mani_dock.expert import DockingExpert, run_episode


@dataclass
class Args:
    episodes: int = 20
    obstacles: int = 2
    seed: int = 20000
    action_noise: float = 0.3


class PhaseCount:
    """The expert, counting the phase it is in at each action it gives."""

    def __init__(self, expert: DockingExpert):
        self.expert, self.steps = expert, Counter()

    def __getattr__(self, name):
        return getattr(self.expert, name)

    def act(self) -> np.ndarray:
        action = self.expert.act()
        self.steps[self.expert.phase] += 1
        return action


def tally(args: Args, smooth_dock: bool) -> dict:
    env = gym.make(
        "MobileDock-v1",
        obs_mode="state",
        detector="none",
        reward_mode="sparse",
        obstacles=args.obstacles,
        control_mode="pd_base_vel_tilt_pos",
    )
    expert = PhaseCount(
        DockingExpert(
            env.unwrapped,
            blind_search=True,
            detour_left=True,
            clearance=0.15,
            smooth_dock=smooth_dock,
        )
    )
    runs = [
        run_episode(env, expert, args.seed + i, action_noise=args.action_noise)
        for i in range(args.episodes)
    ]
    env.close()
    result = dict(
        smooth_dock=smooth_dock,
        docked=sum(r["success"] for r in runs),
        crashed=sum(r["collision"] for r in runs),
        steps=dict(expert.steps),
    )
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

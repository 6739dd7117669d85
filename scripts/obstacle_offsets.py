"""What a policy does on two-obstacle tasks with the obstacles stood further off the straight
line (`MobileDock-v1.set_obstacle_offset`): docks, times out, or what it hits. It measures
whether the obstacle curriculum's first level (`mani_dock/learning/curriculum.py`) is out of a
policy's way.

    python scripts/obstacle_offsets.py --checkpoint models/ppo_paper.pt
    python scripts/obstacle_offsets.py --checkpoint models/ppo_paper.pt --offsets 0 0.2 1 1.2

One JSON line per offset range (the same seeded tasks in each, the oracle in the loop, the
evaluation's 100 s); `failure_geometry.touched` names what a crash hit.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import tyro
from failure_geometry import touched

from mani_dock.evaluate import Args as EvalArgs
from mani_dock.evaluate import make_env, run_task
from mani_dock.learning.policies import make_policy


@dataclass
class Args:
    checkpoint: Path
    """a policy.pt of mani_dock.ppo or mani_dock.bc"""
    offsets: tuple[float, ...] = (0.0, 0.2, 0.6, 0.8)
    """obstacle offset ranges from the line (m), as pairs: lo hi lo hi ..."""
    episodes: int = 20
    seed: int = 100000


def main(args: Args) -> list[dict]:
    if len(args.offsets) % 2 or not args.offsets:
        raise SystemExit(f"--offsets takes pairs of distances, got {args.offsets}")
    if args.episodes < 1:
        raise SystemExit("--episodes must be positive")
    if not args.checkpoint.is_file():
        raise SystemExit(f"--checkpoint {args.checkpoint} does not exist")
    policy = make_policy("ppo", args.checkpoint)
    config = EvalArgs(checkpoint=args.checkpoint, obstacles=2, seed=args.seed)
    env = make_env(config, policy, Path("unused"), "oracle")
    task = env.unwrapped
    rows = []
    for lo, hi in zip(args.offsets[::2], args.offsets[1::2], strict=True):
        task.set_obstacle_offset((lo, hi))
        outcomes: dict[str, int] = {}
        for episode in range(args.episodes):
            result = run_task(env, policy, episode, args.seed + episode)
            if result["collision"]:
                outcome = touched(task)[0]
            else:
                outcome = "docked" if result["success"] else "time-out"
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
        row = dict(checkpoint=str(args.checkpoint), offset_m=[lo, hi], episodes=args.episodes)
        rows.append(row | dict(sorted(outcomes.items())))
        print(json.dumps(rows[-1]), flush=True)
    env.close()
    return rows


if __name__ == "__main__":
    main(tyro.cli(Args))

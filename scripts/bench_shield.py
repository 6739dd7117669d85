"""What the laser safety shield costs per step, side by side in one run: the clone
(`models/bc_sd.pt`) driving one MobileDock-v1 env with two obstacles, with and without
`LaserShield`, in alternating blocks of steps so both see the same machine load (the resets of
new episodes not timed).

    .venv/bin/python scripts/bench_shield.py [--blocks 6 --steps 50]

Last line: JSON with env steps/s for each and their ratio (shielded / plain).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import tyro

from mani_dock.evaluate import Args as EvalArgs
from mani_dock.evaluate import make_env
from mani_dock.learning.policies import make_policy


@dataclass
class Args:
    blocks: int = 6
    """alternating timed blocks per setting"""
    steps: int = 50
    """env steps per block"""
    checkpoint: Path = Path("models/bc_sd.pt")
    seed: int = 100000


def main(args: Args) -> dict:
    if args.blocks <= 0 or args.steps <= 0:
        raise SystemExit("--blocks and --steps must be positive")
    torch.set_num_threads(1)
    drivers = {}
    for shield in (False, True):
        options = EvalArgs(checkpoint=args.checkpoint, obstacles=2, shield=shield)
        policy = make_policy("ppo", args.checkpoint)
        env = make_env(options, policy, Path("/tmp"), "oracle")
        obs, _ = env.reset(seed=args.seed)
        policy.reset(env)
        drivers[shield] = dict(env=env, policy=policy, obs=obs, seconds=0.0, episode=0)
    for _ in range(args.blocks):
        for d in drivers.values():
            for _ in range(args.steps):
                t0 = time.perf_counter()  # steps only: a new episode's room is not timed
                d["obs"], _, terminated, truncated, _ = d["env"].step(d["policy"].act(d["obs"]))
                d["seconds"] += time.perf_counter() - t0
                if bool(terminated) or bool(truncated):
                    d["episode"] += 1
                    d["obs"], _ = d["env"].reset(seed=args.seed + d["episode"])
    steps = args.blocks * args.steps
    result = {
        ("shielded" if shield else "plain"): round(steps / d["seconds"], 2)
        for shield, d in drivers.items()
    }
    result["ratio_shielded_to_plain"] = round(result["shielded"] / result["plain"], 3)
    for d in drivers.values():
        d["env"].close()
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))

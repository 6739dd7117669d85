"""Speed of the learner's vectorized env (`mani_dock.learning.envs.DockVectorEnv`), side by
side in one run: CPU worker processes with one torch thread each (our default) against torch's
default thread count, for 2 and 4 workers, with the policy network acting as in PPO.

    .venv/bin/python scripts/bench_vector_env.py [--steps 200]

Last line: JSON with steps/s per setting and the ratios to the 2-worker default-thread run.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import torch
import tyro

from mani_dock.learning.agent import DockingAgent
from mani_dock.learning.envs import DockVectorEnv, EnvConfig


@dataclass
class Args:
    steps: int = 200
    """timed vector steps per setting"""
    warmup: int = 20
    detector: str = "oracle"


def rate(args: Args, num_envs: int, worker_threads: int) -> float:
    config = EnvConfig(num_envs=num_envs, detector=args.detector, worker_threads=worker_threads)
    envs = DockVectorEnv(config, torch.device("cpu"))
    try:
        space = envs.single_observation_space
        agent = DockingAgent(
            tuple(space["rgb"].shape[:2]), space["state"].shape[0], envs.single_action_space
        )
        obs = envs.reset(0)
        for i in range(args.warmup + args.steps):
            if i == args.warmup:
                t0 = time.perf_counter()
            with torch.no_grad():
                obs = envs.step(agent.act(obs)[0])["obs"]
        return num_envs * args.steps / (time.perf_counter() - t0)
    finally:
        envs.close()


def main(args: Args) -> dict:
    result = {}
    for num_envs in (2, 4):
        for threads, name in ((0, "default_threads"), (1, "one_thread")):
            r = rate(args, num_envs, threads)
            result[f"{num_envs}_workers_{name}"] = round(r, 1)
            print(f"{num_envs} workers, {name}: {r:.1f} env steps/s", flush=True)
    base = result["2_workers_default_threads"]
    result["ratio_to_2_workers_default_threads"] = {
        k: round(v / base, 2) for k, v in list(result.items())
    }
    result.update(steps=args.steps, detector=args.detector, device="cpu")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))

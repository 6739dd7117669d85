"""Speed of MobileDock-v1 on this machine, side by side in one run.

    .venv/bin/python scripts/bench_env.py [--steps 300]

Measures, with random actions: env steps/s in one process (obs_mode rgb: head camera + lidar),
env steps/s of two processes (gymnasium AsyncVectorEnv of CPUGymWrapper envs), obs_mode state
(lidar only), obs_mode rgb with each pattern detector backend, and the raw SAPIEN rate of the
very same scene and cameras (physics substeps + render + read back, no ManiSkill). The ratio
env / raw says what ManiSkill and our Python cost.
Last line: JSON.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import tyro
from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

import mani_dock  # noqa: F401


@dataclass
class Args:
    steps: int = 300
    """timed steps per measurement"""
    warmup: int = 20
    """untimed steps first"""
    seed: int = 0
    model_checkpoint: str = "models/detector.pt"
    """detector checkpoint for the `model` backend (skipped when the file is absent)"""


def env_rate(args: Args, obs_mode: str, **kwargs) -> tuple[float, gym.Env]:
    env = gym.make("MobileDock-v1", obs_mode=obs_mode, reconfiguration_freq=0, **kwargs)
    env.reset(seed=args.seed)
    env.action_space.seed(args.seed)
    for _ in range(args.warmup):
        env.step(env.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(args.steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if bool(terminated) or bool(truncated):
            env.reset()
    return args.steps / (time.perf_counter() - t0), env


def raw_sapien_rate(args: Args, env: gym.Env) -> float:
    """The same scene and cameras driven by SAPIEN directly: substeps, render, read pictures."""
    u = env.unwrapped
    scene = u.scene.sub_scenes[0]
    cameras = [s.camera._render_cameras[0] for s in u._sensors.values()]
    substeps = u._sim_steps_per_control

    def frame():
        for _ in range(substeps):
            scene.step()
        scene.update_render()
        for cam in cameras:
            cam.take_picture()
        cameras[0].get_picture("Color")
        for cam in cameras:
            cam.get_picture("PositionSegmentation")

    for _ in range(args.warmup):
        frame()
    t0 = time.perf_counter()
    for _ in range(args.steps):
        frame()
    return args.steps / (time.perf_counter() - t0)


def two_process_rate(args: Args) -> float:
    def make():
        return CPUGymWrapper(
            gym.make(
                "mani_dock:MobileDock-v1",
                obs_mode="rgb",
                reconfiguration_freq=0,
                detector="none",
                reward_mode="sparse",
            )
        )

    envs = gym.vector.AsyncVectorEnv([make, make], context="forkserver")
    try:
        envs.reset(seed=args.seed)
        envs.action_space.seed(args.seed)
        for _ in range(args.warmup):
            envs.step(envs.action_space.sample())
        t0 = time.perf_counter()
        for _ in range(args.steps // 2):
            envs.step(envs.action_space.sample())
        return 2 * (args.steps // 2) / (time.perf_counter() - t0)
    finally:
        envs.close()


def main(args: Args) -> dict:
    rgb_rate, env = env_rate(args, "rgb", detector="none", reward_mode="sparse")
    print(f"env rgb+lidar, 1 process: {rgb_rate:.1f} steps/s", flush=True)
    raw_rate = raw_sapien_rate(args, env)
    print(f"raw SAPIEN, same scene and cameras: {raw_rate:.1f} frames/s", flush=True)
    env.close()
    state_rate, env = env_rate(args, "state", detector="none", reward_mode="sparse")
    env.close()
    print(f"env state (lidar only), 1 process: {state_rate:.1f} steps/s", flush=True)
    detector_ms = {}
    backends = {"oracle": {}, "classical": {}}
    if Path(args.model_checkpoint).is_file():
        backends["model"] = dict(checkpoint=args.model_checkpoint)
    for name, kwargs in backends.items():
        rate, env = env_rate(args, "rgb", detector=name, detector_kwargs=kwargs)
        env.close()
        detector_ms[name] = round(1000 / rate, 2)
        print(f"env rgb+lidar, detector {name}: {rate:.1f} steps/s", flush=True)
    detector_ms["none"] = round(1000 / rgb_rate, 2)
    two_rate = two_process_rate(args)
    print(f"env rgb+lidar, 2 processes: {two_rate:.1f} steps/s in all", flush=True)
    result = dict(
        env_steps_per_s=round(rgb_rate, 1),
        raw_sapien_frames_per_s=round(raw_rate, 1),
        ratio=round(rgb_rate / raw_rate, 3),
        state_env_steps_per_s=round(state_rate, 1),
        two_process_env_steps_per_s=round(two_rate, 1),
        ms_per_step_by_detector=detector_ms,
        steps=args.steps,
        device="cpu",
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))

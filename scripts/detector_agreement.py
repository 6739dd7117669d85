"""How often a detector backend agrees with the oracle on the frames the robot really sees.

    .venv/bin/python scripts/detector_agreement.py --detector classical --episodes 5

Drives the privileged expert for a few episodes (obs_mode rgb) and compares, frame by frame,
the backend's box with the oracle's (the segmentation's). Last line: JSON with recall at
IoU >= 0.5 on frames where the pattern is visible (>= 50 px), false alarms on frames without
it, and the backend's milliseconds per frame.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import gymnasium as gym
import tyro
from torchvision.ops import box_iou

import mani_dock  # noqa: F401
from mani_dock.expert import DockingExpert
from mani_dock.task.detection import CameraFrame, make_detector


@dataclass
class Args:
    detector: str = "classical"
    """backend to compare with the oracle: classical or model"""
    detector_kwargs: dict[str, str] = field(default_factory=dict)
    """e.g. checkpoint=models/detector.pt for the model backend"""
    episodes: int = 5
    seed: int = 0
    obstacles: int = 0


def main(args: Args) -> dict:
    backend = make_detector(args.detector, **args.detector_kwargs)
    env = gym.make("MobileDock-v1", obs_mode="rgb", obstacles=args.obstacles)
    u = env.unwrapped
    expert = DockingExpert(u)
    visible = hits = empty = alarms = frames = 0
    seconds = 0.0
    for episode in range(args.episodes):
        env.reset(seed=args.seed + episode)
        expert.reset()
        while True:
            obs, _, terminated, truncated, _ = env.step(expert.act())
            oracle = u._last_detection
            t0 = time.perf_counter()
            found = backend(CameraFrame(rgb=obs["sensor_data"]["head_camera"]["rgb"]))
            seconds += time.perf_counter() - t0
            frames += 1
            if oracle.found[0] and oracle.areas[0] >= 50:
                visible += 1
                hits += int(found.found[0] and box_iou(found.boxes, oracle.boxes)[0, 0] >= 0.5)
            elif not oracle.found[0]:
                empty += 1
                alarms += int(found.found[0])
            if bool(terminated) or bool(truncated):
                break
        print(f"episode {episode + 1}/{args.episodes}: recall so far {hits / max(visible, 1):.3f}")
    env.close()
    result = dict(
        detector=args.detector,
        frames=frames,
        visible_frames=visible,
        recall_iou50=round(hits / max(visible, 1), 4),
        empty_frames=empty,
        false_alarm_rate=round(alarms / max(empty, 1), 4),
        ms_per_frame=round(1000 * seconds / max(frames, 1), 3),
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))

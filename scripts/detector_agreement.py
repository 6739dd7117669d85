"""How often a detector backend agrees with the oracle on the frames the robot really sees.

    .venv/bin/python scripts/detector_agreement.py --detector classical --episodes 5
    .venv/bin/python scripts/detector_agreement.py --detector model \
        --detector-kwargs checkpoint models/detector.pt --policy models/ppo_shield.pt --shield \
        --obstacles 2 --episodes 40 --seed 200000 --thresholds 0.5 0.6 0.7 0.8 0.9

Drives the privileged expert (or, with `--policy`, a trained policy with the oracle in the loop,
so the frames include its search) for a few episodes and compares, frame by frame, the backend's
box with the oracle's (the segmentation's). One JSON line per score threshold (`--thresholds`,
the model backend's `score_threshold`, swept over one pass): recall at IoU >= 0.5 on frames
where the pattern is visible (>= 50 px), false alarms on frames without it, and false boxes on
frames with it (a box at IoU < 0.1 with the pattern's); the same recall by the charging
contacts' distance from the docking point (`--distance-edges`: where in the approach frames are
missed); and the backend's milliseconds per frame.
"""

from __future__ import annotations

import bisect
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import torch
import tyro
from torchvision.ops import box_iou

import mani_dock  # noqa: F401
from mani_dock.evaluate import Args as EvalArgs
from mani_dock.evaluate import make_env
from mani_dock.expert import DockingExpert
from mani_dock.learning.policies import make_policy
from mani_dock.task.detection import CameraFrame, make_detector


@dataclass
class Args:
    detector: str = "classical"
    """backend to compare with the oracle: classical or model"""
    detector_kwargs: dict[str, str] = field(default_factory=dict)
    """e.g. `checkpoint models/detector.pt` for the model backend"""
    episodes: int = 5
    seed: int = 0
    obstacles: int = 0
    policy: Path | None = None
    """drive this policy checkpoint (the oracle in the loop) instead of the expert"""
    shield: bool = False
    """drive the policy through the laser shield"""
    thresholds: tuple[float, ...] = ()
    """score thresholds to report (the model backend runs at the lowest); none: the boxes the
    backend finds, at its own threshold"""
    distance_edges: tuple[float, ...] = (0.5, 1.0, 2.0)
    """metres from the docking point that split the recall by distance"""


def _driver(args: Args):
    """(env, the frame in an observation, reset(), act(obs)) of the expert or the policy."""
    if args.policy is None:
        env = gym.make("MobileDock-v1", obs_mode="rgb", obstacles=args.obstacles)
        expert = DockingExpert(env.unwrapped)
        frame = lambda obs: obs["sensor_data"]["head_camera"]["rgb"]  # noqa: E731
        return env, frame, expert.reset, lambda obs: expert.act()
    policy = make_policy("ppo", args.policy, "cpu")
    eval_args = EvalArgs(checkpoint=args.policy, obstacles=args.obstacles, shield=args.shield)
    env = make_env(eval_args, policy, Path("/dev/null"), "oracle")
    return env, lambda obs: obs["rgb"], lambda: policy.reset(env), policy.act


def _distance_bins(edges: tuple[float, ...]) -> list[str]:
    """Labels of the distance bins that `edges` split [0, inf) into, e.g. "0-0.5", "2+"."""
    bounds = [0.0, *edges]
    inner = [f"{lo:g}-{hi:g}" for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    return [*inner, f"{bounds[-1]:g}+"]


def main(args: Args) -> list[dict]:
    if not all(0.0 <= t <= 1.0 for t in args.thresholds):
        raise SystemExit(f"--thresholds must be scores in [0, 1], got {args.thresholds}")
    if list(args.distance_edges) != sorted(set(args.distance_edges)) or any(
        e <= 0 for e in args.distance_edges
    ):
        raise SystemExit(f"--distance-edges must rise and be > 0, got {args.distance_edges}")
    if args.shield and args.policy is None:
        raise SystemExit("--shield drives a --policy through the shield; the expert needs none")
    kwargs: dict = dict(args.detector_kwargs)
    if args.detector == "model" and args.thresholds:
        kwargs["score_threshold"] = min(args.thresholds)
    backend = make_detector(args.detector, **kwargs)
    torch.set_num_threads(1)
    env, frame_of, reset, act = _driver(args)
    u = env.unwrapped
    # a found box's score, 1 above every threshold where none is asked for
    cuts = args.thresholds or (0.0,)
    counts = {t: dict(hits=0, alarms=0, false_boxes=0) for t in cuts}
    bins = _distance_bins(args.distance_edges)
    by_distance = {t: {b: 0 for b in bins} for t in cuts}  # hits per distance bin
    visible_by_distance = {b: 0 for b in bins}
    visible = empty = frames = 0
    seconds = 0.0
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        reset()
        while True:
            obs, _, terminated, truncated, info = env.step(act(obs))
            where = bins[bisect.bisect_right(args.distance_edges, float(info["dock_distance"]))]
            oracle = u._last_detection
            t0 = time.perf_counter()
            found = backend(CameraFrame(rgb=frame_of(obs)))
            seconds += time.perf_counter() - t0
            frames += 1
            score = (float(found.scores[0]) if args.thresholds else 1.0) if found.found[0] else -1.0
            if oracle.found[0]:
                iou = float(box_iou(found.boxes, oracle.boxes)[0, 0]) if found.found[0] else 0.0
                seen = bool(oracle.areas[0] >= 50)
                visible += seen
                visible_by_distance[where] += seen
                for t, c in counts.items():
                    hit = int(seen and score >= t and iou >= 0.5)
                    c["hits"] += hit
                    by_distance[t][where] += hit
                    c["false_boxes"] += int(score >= t and iou < 0.1)
            else:
                empty += 1
                for t, c in counts.items():
                    c["alarms"] += int(score >= t)
            if bool(terminated) or bool(truncated):
                break
        print(f"episode {episode + 1}/{args.episodes}: {frames} frames", flush=True)
    env.close()
    rows = []
    for t, c in counts.items():
        rows.append(
            dict(
                detector=args.detector,
                driver=str(args.policy or "expert"),
                obstacles=args.obstacles,
                score_threshold=t if args.thresholds else "the backend's",
                frames=frames,
                visible_frames=visible,
                recall_iou50=round(c["hits"] / max(visible, 1), 4),
                empty_frames=empty,
                false_alarm_rate=round(c["alarms"] / max(empty, 1), 4),
                false_boxes=c["false_boxes"],
                recall_iou50_by_dock_distance_m={
                    b: dict(
                        visible_frames=visible_by_distance[b],
                        recall=round(by_distance[t][b] / max(visible_by_distance[b], 1), 4),
                    )
                    for b in bins
                },
                ms_per_frame=round(1000 * seconds / max(frames, 1), 3),
            )
        )
        print(json.dumps(rows[-1]))
    return rows


if __name__ == "__main__":
    main(tyro.cli(Args))
